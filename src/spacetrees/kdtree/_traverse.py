"""k-d tree traversal: front-to-back near/far child order with the ray's parametric interval.

The classic recursive ray traversal of a k-d tree (Jansen 1986; Havran 2000, "Heuristic Ray Shooting
Algorithms", algorithm TA_rec_B in its stack form): at an interior node the interval ``[tn, tf]`` is
split at the plane crossing (:func:`spacetrees._kernels.planes.plane_split`); the near child is visited
first and the far one pushed with its interval. Closest hit resumes only at pushed nodes that start
no later than the best hit (widened by the ray's slack), so it stops at the first leaf whose hit lies
safely inside that leaf's interval; the test is made on the pushed intervals rather than on the
leaf's own, because a ray lying in a splitting plane visits both sides over the same interval. Triangles listed in several leaves are
tested once per ray where a small direct-mapped mailbox (keyed by scene prim id) remembers them (skips in ``counters[:, 2]``),
and ``count``/``intersect_all`` report each triangle once exactly (hits are de-duplicated).

Node records are read through flat ``(2k,)`` views (word ``2k + 1`` the code, ``2k`` the float32
plane) with unsigned indices (no negative-index wrap-around code on the per-step path), and the empty-leaf bits of an interior code let the walk pass over an empty child instead of
descending into it (no push, pop or leaf visit for empty space; measured 8-15% fewer ns/ray on random
rays over bunny, dragon and sphere, single-threaded).

Closest-hit queries walk incoherent rays two at a time per thread, with branch-free steps, so that
the core overlaps two independent descents (see :func:`closest`); the other queries, coherent rays
(one shared origin) and rays needing the exact split walk one ray at a time, in one walk
(:func:`_walk`) whose ``mode`` (``CLOSEST``, ``ANY``, ``ALL``; a constant at each call site) says what a
leaf does with a hit and which pending nodes are taken. Both walks share the set-up (:func:`_start`),
the leaf (:func:`_leaf`) and the resume rule (:func:`_resume`).

Each step computes the plane crossing as ``p * (1/d) - o/d`` from per-ray, per-axis constants
(:func:`_axes`) picked by the node's axis, with a per-ray widening: a random ray's descent is bound by
the latency of this load-compute-compare chain (its branches are unpredictable), so the chain is kept
short (measured 15-20% fewer ns/ray on random rays over bunny and dragon, single-threaded). Sibling
nodes are stored side by side in cache-line treelets (layout version 3, :func:`spacetrees.kdtree._build.treelet_order`).

The stack holds at most one entry per level, so ``STACK_SIZE > max_depth`` (checked at build and on
load) means it can never overflow.
"""

from __future__ import annotations

import numpy as np

from .._kernels import queries
from .._kernels.queries import count_work
from .._config import RAY_CHUNK, chunk_kernel, inline_kernel, kernel, run_in_threads
from .._kernels.floats import EPS as _EPS, INF, t_err, widen
from .._kernels.hits import MAILBOX, closer, mailbox_seen, unique_hits
from .._kernels.rays import ray_begin, ray_watertight
from .._kernels.triangles import tri_hit
from .._kernels.volumes import ray_interval_box
from .._kernels.planes import plane_split

#: Traversal stack entries; the builder caps ``max_depth`` below this.
STACK_SIZE = 72


@kernel
def _scale(box):
    s = 0.0
    for q in range(6):
        s = max(s, abs(box[q]))
    return s


@inline_kernel
def _root_interval(box, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    lo = (box[0], box[1], box[2])
    hi = (box[3], box[4], box[5])
    ok, t0, t1 = ray_interval_box(lo, hi, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    t0 = max(tmin, t0 - t_err(t0, slack))
    return ok, t0, t1


@inline_kernel
def _axes(rv, ox, oy, oz, ix, iy, iz, scale, slack):
    """Fill ``rv`` (12,) with the ray's per-axis step constants: for axis ``a``, ``rv[4a:4a+4]`` =
    ``(1/d, o/d, widening, o)``.

    A plane crossing is computed as ``p * (1/d) - o/d`` (one fused step on the per-node path instead of
    a subtraction and a product); its absolute error is below ``3 eps (|p| + |o|) / |d|``, bounded with
    ``|p| <= scale`` by the widening ``8 eps (|o| + scale) / |d| + slack``, constant per ray and axis.
    """
    _axis(rv, 0, ox, ix, scale, slack)
    _axis(rv, 4, oy, iy, scale, slack)
    _axis(rv, 8, oz, iz, scale, slack)


@inline_kernel
def _axis(rv, k, o, inv, scale, slack):
    rv[k] = inv
    rv[k + 1] = o * inv
    e = 8.0 * _EPS * (abs(o) + scale) * abs(inv) + slack
    rv[k + 2] = e if e < INF else INF  # (NaN for a zero component, whose planes take the exact path)
    rv[k + 3] = o


@inline_kernel
def _descend(nodes, splits, node, rv, tn, tf, stack, stack_t0, stack_t1, sp):
    """From ``node`` go down to a leaf along the near children, pushing far children.

    ``rv`` holds the ray's per-axis constants (:func:`_axes`), read by the node's axis: loads
    instead of a three-way branch, and a short dependency chain per step (load, fused plane
    distance, compare), which is what a random ray's descent waits on. A direction component that is
    zero (or so small that its reciprocal overflows) makes the ray parallel to the plane: only the
    side holding the origin is visited, both when the origin lies in the plane (the exact
    :func:`spacetrees._kernels.planes.plane_split`, also taken when a product overflows).

    Returns ``(leaf, tn, tf, sp, visits, ok)``; ``ok`` is False when the interval emptied.
    """
    visits = 0
    while True:
        code = nodes[np.uint64(2 * node + 1)]
        if code < 0:
            return node, tn, tf, sp, visits, True
        visits += 1
        p = np.float64(splits[np.uint64(2 * node)])
        c = np.int64(code)
        a4 = np.uint64(4 * (c & 3))
        low = c >> 4
        inv = rv[a4]
        ts = p * inv - rv[a4 + np.uint64(1)]
        if abs(ts) < INF:
            e = rv[a4 + np.uint64(2)]
            near = 0 if inv > 0.0 else 1
            ntf = min(tf, ts + e)
            ftn = max(tn, ts - e)
            vn = tn <= ntf
            vf = ftn <= tf
        else:
            # a zero direction component (reciprocal +-inf), or an overflowing product: the exact split
            near, vn, ntf, vf, ftn = plane_split(rv[a4 + np.uint64(3)], 1.0 / inv, inv, p, tn, tf,
                                                 rv[a4 + np.uint64(2)])
        # an empty-leaf child (flag bits 4: low, 8: high) is passed over, not visited
        if near == 0:
            nc = low
            fc = low + 1
            if c & 4:
                vn = False
            if c & 8:
                vf = False
        else:
            nc = low + 1
            fc = low
            if c & 8:
                vn = False
            if c & 4:
                vf = False
        if vn and vf:
            stack[np.uint64(sp)] = fc
            stack_t0[np.uint64(sp)] = ftn
            stack_t1[np.uint64(sp)] = tf
            sp += 1
            node = nc
            tf = ntf
        elif vn:
            node = nc
            tf = ntf
        elif vf:
            node = fc
            tn = ftn
        else:
            return node, tn, tf, sp, visits, False


@inline_kernel
def _fast_axis(o, inv, scale):
    """True when the plane crossings ``p * inv - o * inv`` of an axis cannot overflow (``|p| <= scale``):
    a finite reciprocal and ``(|o| + scale) |inv| < 1e300``."""
    return abs(inv) < INF and (abs(o) + scale) * abs(inv) < 1e300


@inline_kernel
def _start(i, box, empty, O, D, TMIN, TMAX, scale, rv, mbox):
    """Set-up of ray ``i`` shared by every walk: its interval clipped to the root box, the watertight
    test's constants, the step constants in ``rv`` (:func:`_axes`) and an empty mailbox.

    Returns ``(ok, fast, tmin, tmax, tn, tf, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz)``: ``ok``
    False when the ray has nothing to visit, ``fast`` True when no axis needs the exact split
    (:func:`_fast_axis`).
    """
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
    ok = (tmin <= tmax) and not empty
    tn = 0.0
    tf = 0.0
    if ok:
        ok, tn, tf = _root_interval(box, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
    fast = _fast_axis(ox, ix, scale) and _fast_axis(oy, iy, scale) and _fast_axis(oz, iz, scale)
    if ok:
        _axes(rv, ox, oy, oz, ix, iy, iz, scale, slack)
        for q in range(MAILBOX):  # (a loop, not an array expression: see chunk_kernel)
            mbox[q] = -1
    return ok, fast, tmin, tmax, tn, tf, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz


#: Walk modes, constants at each call site of :func:`_walk` and :func:`_leaf`: what a leaf does with a hit
#: and how pending nodes are pruned. ``count`` and ``fill`` both walk ``ALL`` (one compiled walk).
CLOSEST, ANY, ALL = 0, 1, 2


@inline_kernel
def _leaf(mode, node, nodes, tris, prim_ids, mbox, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax, best_t, best_p,
          bu, bv, buf_p, buf_t, nh):
    """The triangles of leaf ``node`` (mailboxed): ``CLOSEST`` keeps the best hit and shrinks ``tmax`` to
    it, ``ANY`` stops at the first hit, ``ALL`` counts every hit in ``nh`` and stores those that fit in
    ``buf_p, buf_t`` (see :func:`_all_rays`).

    Returns ``(tmax, best_t, best_p, bu, bv, nh, tests, skips)``: scalars only (an array reassigned in
    the walk's loop would cost reference counting on every step).
    """
    cnt = -1 - np.int64(nodes[np.uint64(2 * node + 1)])
    first = np.int64(nodes[np.uint64(2 * node)])
    tests = 0
    skips = 0
    for j in range(first, first + cnt):
        if mailbox_seen(mbox, prim_ids[j]):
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
                best_t = t
                best_p = p
                break
            else:
                if nh < buf_p.shape[0]:
                    buf_p[nh] = p
                    buf_t[nh] = t
                nh += 1
    return tmax, best_t, best_p, bu, bv, nh, tests, skips


@inline_kernel
def _resume(mode, sp, best_t, slack, stack, stack_t0, stack_t1):
    """Pop the next pending node; returns ``(found, node, tn, tf, sp)``.

    ``CLOSEST`` pops to the nearest pending node that may hold a closer hit: once the best hit lies
    (safely) inside the current leaf's interval, every pending node starts beyond it and the walk
    stops. (Not tested against the leaf's own interval: a ray lying in a splitting plane visits both
    sides over the same interval.) The other modes take every pending node.
    """
    wt = widen(best_t, slack)
    while sp > 0:
        sp -= 1
        if mode != CLOSEST or stack_t0[sp] <= wt:
            return True, stack[sp], stack_t0[sp], stack_t1[sp], sp
    return False, 0, 0.0, 0.0, 0


@inline_kernel
def _walk(mode, i, box, empty, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, stack, stack_t0, stack_t1,
          mbox, rv, buf_p, buf_t):
    """Walk of ray ``i`` alone (branchy steps, the exact split where needed), by ``mode``.

    Returns ``(t, prim, u, v, nh, visits, tests, skips)``: the best hit (``CLOSEST``), a hit (``ANY``,
    ``prim`` -1 if none), or (``ALL``) the number of hits found, the first of them in the buffers.
    """
    best_t = INF
    best_p = -1
    bu = 0.0
    bv = 0.0
    nh = 0
    visits = 0
    tests = 0
    skips = 0
    ok, _, tmin, tmax, tn, tf, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz = _start(
        i, box, empty, O, D, TMIN, TMAX, scale, rv, mbox)
    node = 0
    sp = 0
    while ok:
        node, tn, tf, sp, vis, live = _descend(nodes, splits, node, rv, tn, tf, stack, stack_t0, stack_t1, sp)
        visits += vis
        if live:
            visits += 1
            tmax, best_t, best_p, bu, bv, nh, nt, ns = _leaf(
                mode, node, nodes, tris, prim_ids, mbox, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax, best_t,
                best_p, bu, bv, buf_p, buf_t, nh)
            tests += nt
            skips += ns
            if mode == ANY and best_p >= 0:
                break
        ok, node, tn, tf, sp = _resume(mode, sp, best_t, slack, stack, stack_t0, stack_t1)
    return best_t, best_p, bu, bv, nh, visits, tests, skips


@inline_kernel
def _scratch():
    """One walk's scratch: the stack (node, entry and exit distances), the mailbox and the step constants
    (:func:`_axes`). (``CLOSEST`` and ``ANY`` walks pass stack rows as the hit buffers they never touch.)"""
    return (np.empty(STACK_SIZE, np.int64), np.empty(STACK_SIZE), np.empty(STACK_SIZE), np.empty(MAILBOX, np.int64),
            np.empty(12))


# The kernels that walk a chunk of rays (``_*_rays``, ``_lanes_chunk``) are compiled on their own and
# called from thin loops over ranges, instead of being inlined into them: Numba's parallel passes and its
# IR-level inlining grow far faster than the loop body (every inlined call site re-runs the front end on
# the callee and deep-copies its IR), and the inlined two-lane walk took ~55 s to compile. They are
# compiled with ``parallel=True`` although they hold no parallel loop (:func:`spacetrees._config.chunk_kernel`;
# the threads run ranges of rays, see :func:`closest`): the parallel pipeline's copy propagation removes the copies of
# array arguments that inlining makes, whose reference counting (an atomic increment and decrement per
# inlined call, per ray and per leaf, left in place by a plain ``@kernel``) made the walks 1.6-5x slower.
# All scratch is filled by loops, not array expressions, which that pipeline would turn into parallel
# loops of their own.


@chunk_kernel
def _closest_rays(start, end, flags, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t, out_prim,
                  out_u, out_v, counters):
    """Closest hits of rays ``start:end`` walked one at a time: all of them when ``flags`` is empty, else
    those flagged in ``flags[: end - start]``."""
    stack, stack_t0, stack_t1, mbox, rv = _scratch()
    empty = nodes.shape[0] == 0
    for i in range(start, end):
        if flags.shape[0] == 0 or flags[i - start]:
            t, p, u, v, _, visits, tests, skips = _walk(
                CLOSEST, i, box, empty, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, stack, stack_t0,
                stack_t1, mbox, rv, stack, stack_t0)
            out_t[i] = t
            out_prim[i] = p
            out_u[i] = u
            out_v[i] = v
            count_work(counters, i, visits, tests, skips)


@chunk_kernel
def _any_rays(start, end, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_prim, counters):
    """A hit (or -1) of each ray ``start:end``."""
    stack, stack_t0, stack_t1, mbox, rv = _scratch()
    empty = nodes.shape[0] == 0
    for i in range(start, end):
        _, p, _, _, _, visits, tests, skips = _walk(
            ANY, i, box, empty, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, stack, stack_t0, stack_t1,
            mbox, rv, stack, stack_t0)
        out_prim[i] = p
        count_work(counters, i, visits, tests, skips)


@chunk_kernel
def _all_rays(start, end, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, offsets, out_count, out_prim,
              out_t, counters):
    """Every hit of rays ``start:end``, de-duplicated and sorted by ``(t, prim)``: counted into
    ``out_count`` when ``offsets`` is empty (``count``), else written to ``out_prim, out_t`` from
    ``offsets[i]`` (``fill``, rays with a hit only). A ray with more hits than the buffers hold is
    walked again with buffers that fit (same walk, same hits and counters)."""
    stack, stack_t0, stack_t1, mbox, rv = _scratch()
    buf_p = np.empty(64, np.int64)
    buf_t = np.empty(64)
    empty = nodes.shape[0] == 0
    counting = offsets.shape[0] == 0
    for i in range(start, end):
        if counting or offsets[i + 1] > offsets[i]:
            while True:  # (one call site: each inlined walk costs compile time)
                _, _, _, _, nh, visits, tests, skips = _walk(
                    ALL, i, box, empty, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, stack, stack_t0,
                    stack_t1, mbox, rv, buf_p, buf_t)
                if nh <= buf_p.shape[0]:
                    break
                buf_p = np.empty(2 * nh, np.int64)
                buf_t = np.empty(2 * nh)
            nh = unique_hits(buf_p, buf_t, nh)
            if counting:
                out_count[i] = nh
                count_work(counters, i, visits, tests, skips)
            else:
                for q in range(min(nh, offsets[i + 1] - offsets[i])):
                    out_prim[offsets[i] + q] = buf_p[q]
                    out_t[offsets[i] + q] = buf_t[q]


@inline_kernel
def _lane_start(i, box, empty, O, D, TMIN, TMAX, scale, rv, fs, ks, mbox):
    """Set up ray ``i`` in a lane of :func:`closest`; returns ``(state, tn, tf)``: 1 when the ray is live
    in the lane, 0 when it is already done (a miss, written by :func:`_lane_finish`), 2 when one of its
    axes needs the exact plane split: left to the one-ray walk.

    Lane state (row views): ``rv`` the step constants, ``fs`` = ``(tmin, tmax, best_t, u, v, slack, sx,
    sy, sz, okx, oky, okz)``, ``ks`` = ``(kx, ky, kz, best_prim, visits, tests, skips, ray)``.
    """
    ok, fast, tmin, tmax, tn, tf, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz = _start(
        i, box, empty, O, D, TMIN, TMAX, scale, rv, mbox)
    if ok and not fast:
        return 2, tn, tf
    ks[7] = i
    ks[3] = -1
    ks[4] = 0
    ks[5] = 0
    ks[6] = 0
    fs[2] = INF
    fs[3] = 0.0
    fs[4] = 0.0
    if not ok:
        return 0, tn, tf
    fs[0] = tmin
    fs[1] = tmax
    fs[5] = slack
    fs[6] = sx
    fs[7] = sy
    fs[8] = sz
    fs[9] = okx
    fs[10] = oky
    fs[11] = okz
    ks[0] = kx
    ks[1] = ky
    ks[2] = kz
    return 1, tn, tf


@inline_kernel
def _lane_finish(fs, ks, out_t, out_prim, out_u, out_v, counters):
    i = ks[7]
    out_t[i] = fs[2]
    out_prim[i] = ks[3]
    out_u[i] = fs[3]
    out_v[i] = fs[4]
    count_work(counters, i, ks[4], ks[5], ks[6])


@inline_kernel
def _lane_fill(nxt, start, end, box, empty, O, D, TMIN, TMAX, scale, rv, fs, ks, mbox, single, out_t, out_prim, out_u,
               out_v, counters):
    """Take the chunk's next rays into a lane until one is live; returns ``(live, tn, tf, nxt, left)``. A ray
    with nothing to visit is finished at once, one needing the exact split is flagged in ``single``
    (``left`` counts them)."""
    left = 0
    while nxt < end:
        state, tn, tf = _lane_start(nxt, box, empty, O, D, TMIN, TMAX, scale, rv, fs, ks, mbox)
        nxt += 1
        if state == 1:
            return True, tn, tf, nxt, left
        if state == 0:
            _lane_finish(fs, ks, out_t, out_prim, out_u, out_v, counters)
        else:
            single[nxt - 1 - start] = True
            left += 1
    return False, 0.0, 0.0, nxt, left


@inline_kernel
def _lane_advance(node, tn, tf, sp, nodes, splits, tris, prim_ids, rv, fs, ks, mbox, stack, stack_t0,
                  stack_t1, no_p, no_t, out_t, out_prim, out_u, out_v, counters):
    """One step of a lane: an interior node (branch-free near/far choice, no exact-split branch, which
    would turn the selects back into branches: lanes only take rays whose every axis passes
    :func:`_fast_axis`), or a leaf and the resume rule. Returns ``(node, tn, tf, sp, live)``; ``live``
    is False once the ray is done (and its hit written)."""
    code = nodes[np.uint64(2 * node + 1)]
    ks[4] += 1
    if code >= 0:
        p = np.float64(splits[np.uint64(2 * node)])
        c = np.int64(code)
        a4 = np.uint64(4 * (c & 3))
        low = c >> 4
        inv = rv[a4]
        ts = p * inv - rv[a4 + np.uint64(1)]
        e = rv[a4 + np.uint64(2)]
        near = np.int64(inv < 0.0)
        ntf = min(tf, ts + e)
        ftn = max(tn, ts - e)
        # an empty-leaf child (flag bits 4: low, 8: high) is passed over, not visited
        vn = (tn <= ntf) & (((c >> (2 + near)) & 1) == 0)
        vf = (ftn <= tf) & (((c >> (3 - near)) & 1) == 0)
        vni = np.int64(vn)
        vfi = np.int64(vf)
        if (vni | vfi) != 0:
            nc = low + near
            fc = low + 1 - near
            # the far child is written always, kept only when both sides are visited
            stack[np.uint64(sp)] = fc
            stack_t0[np.uint64(sp)] = ftn
            stack_t1[np.uint64(sp)] = tf
            sp += vni & vfi
            node = fc + vni * (nc - fc)
            tn2 = tn if vn else ftn
            tf2 = ntf if vn else tf
            return node, tn2, tf2, sp, True
    else:
        tmax, best_t, best_p, bu, bv, _, nt, ns = _leaf(
            CLOSEST, node, nodes, tris, prim_ids, mbox, fs[9], fs[10], fs[11], ks[0], ks[1], ks[2], fs[6], fs[7],
            fs[8], fs[0], fs[1], fs[2], ks[3], fs[3], fs[4], no_p, no_t, 0)
        fs[1] = tmax
        fs[2] = best_t
        ks[3] = best_p
        fs[3] = bu
        fs[4] = bv
        ks[5] += nt
        ks[6] += ns
    found, node, tn, tf, sp = _resume(CLOSEST, sp, fs[2], fs[5], stack, stack_t0, stack_t1)
    if not found:
        _lane_finish(fs, ks, out_t, out_prim, out_u, out_v, counters)
    return node, tn, tf, sp, found


@inline_kernel
def _shared_origin(O, start, end):
    """True when rays ``start:end`` share one origin (a pinhole camera's chunk of rays)."""
    for i in range(start + 1, end):
        if O[i, 0] != O[start, 0] or O[i, 1] != O[start, 1] or O[i, 2] != O[start, 2]:
            return False
    return True


@chunk_kernel
def _lanes_chunk(start, end, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t, out_prim, out_u,
                 out_v, counters):
    """Closest hits of rays ``start:end`` walked in two lanes; the rays left to the one-ray walk (an axis
    needing the exact split) are flagged and walked by :func:`_closest_rays` at the end."""
    empty = nodes.shape[0] == 0
    stack = np.empty((2, STACK_SIZE), np.int64)
    stack_t0 = np.empty((2, STACK_SIZE))
    stack_t1 = np.empty((2, STACK_SIZE))
    mbox = np.empty((2, MAILBOX), np.int64)
    rv = np.empty((2, 12))
    fs = np.empty((2, 12))
    ks = np.empty((2, 8), np.int64)
    no_p = np.empty(0, np.int64)
    no_t = np.empty(0)
    single = np.empty(end - start, np.bool_)
    for q in range(end - start):
        single[q] = False
    left = 0
    # one set of row views per lane, made once per chunk
    st0, sa0, sb0, mb0, rv0, fs0, ks0 = stack[0], stack_t0[0], stack_t1[0], mbox[0], rv[0], fs[0], ks[0]
    st1, sa1, sb1, mb1, rv1, fs1, ks1 = stack[1], stack_t0[1], stack_t1[1], mbox[1], rv[1], fs[1], ks[1]
    nxt = start
    live0 = False
    live1 = False
    n0 = 0
    tn0 = 0.0
    tf0 = 0.0
    sp0 = 0
    n1 = 0
    tn1 = 0.0
    tf1 = 0.0
    sp1 = 0
    while True:
        if not live0:
            live0, tn0, tf0, nxt, k = _lane_fill(nxt, start, end, box, empty, O, D, TMIN, TMAX, scale, rv0, fs0, ks0,
                                                 mb0, single, out_t, out_prim, out_u, out_v, counters)
            n0 = 0
            sp0 = 0
            left += k
        if not live1:
            live1, tn1, tf1, nxt, k = _lane_fill(nxt, start, end, box, empty, O, D, TMIN, TMAX, scale, rv1, fs1, ks1,
                                                 mb1, single, out_t, out_prim, out_u, out_v, counters)
            n1 = 0
            sp1 = 0
            left += k
        if not (live0 or live1):
            break
        if live0:
            n0, tn0, tf0, sp0, live0 = _lane_advance(n0, tn0, tf0, sp0, nodes, splits, tris, prim_ids, rv0, fs0, ks0,
                                                     mb0, st0, sa0, sb0, no_p, no_t, out_t, out_prim, out_u, out_v,
                                                     counters)
        if live1:
            n1, tn1, tf1, sp1, live1 = _lane_advance(n1, tn1, tf1, sp1, nodes, splits, tris, prim_ids, rv1, fs1, ks1,
                                                     mb1, st1, sa1, sb1, no_p, no_t, out_t, out_prim, out_u, out_v,
                                                     counters)
    if left:
        _closest_rays(start, end, single, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t,
                      out_prim, out_u, out_v, counters)


@chunk_kernel
def _closest_range(start, end, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t, out_prim, out_u,
                   out_v, counters):
    """Closest hits of rays ``start:end``, chunk by chunk: a chunk of rays sharing one origin walks one ray
    at a time (:func:`_closest_rays`), others two at a time (:func:`_lanes_chunk`)."""
    every = np.empty(0, np.bool_)
    for c in range(start, end, RAY_CHUNK):
        stop = min(end, c + RAY_CHUNK)
        if _shared_origin(O, c, stop):  # coherent: the one-ray walk, no lane scratch allocated
            _closest_rays(c, stop, every, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t,
                          out_prim, out_u, out_v, counters)
        else:
            _lanes_chunk(c, stop, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t, out_prim,
                         out_u, out_v, counters)


def closest(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters):
    """Closest hits: incoherent rays two at a time per thread, coherent ones one at a time.

    A random ray's descent is a chain of dependent steps whose branches are unpredictable: every
    mispredicted branch stalls the core, and a branch-free step exposes the whole latency of the
    chain. Two rays walked together, each with branch-free steps, give the core two independent
    chains to overlap (measured 1.25-1.3x more random rays per second on bunny and dragon,
    single-threaded, same hits and counters). Rays that share one origin (a pinhole camera's) take
    the same paths, which the branch predictor learns: a chunk of them is walked one ray at a time
    with branchy steps (1.2x faster there than two lanes), as are rays with an axis that needs the
    exact plane split. A lane that finishes takes the chunk's next ray.

    The two-lane walk is compiled for float32 triangles only (the default storage, the one
    benchmarked); a tree storing float64 triangles walks every ray alone.
    """
    scale = _scale(box)
    if tris.dtype == np.float32:
        def part(a, b):
            _closest_range(a, b, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t, out_prim, out_u,
                           out_v, counters)
    else:
        every = np.empty(0, np.bool_)

        def part(a, b):
            _closest_rays(a, b, every, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_t, out_prim,
                          out_u, out_v, counters)
    run_in_threads(part, O.shape[0], min_rows=RAY_CHUNK)


def any_hit(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_prim, counters):
    scale = _scale(box)

    def part(a, b):
        _any_rays(a, b, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, out_prim, counters)
    run_in_threads(part, O.shape[0], min_rows=RAY_CHUNK)


def count(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_count, counters):
    scale = _scale(box)
    offsets = np.empty(0, np.int64)
    no_p = np.empty(0, np.int64)
    no_t = np.empty(0)

    def part(a, b):
        _all_rays(a, b, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, offsets, out_count, no_p, no_t,
                  counters)
    run_in_threads(part, O.shape[0], min_rows=RAY_CHUNK)


def fill(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, offsets, out_prim, out_t):
    scale = _scale(box)
    no_count = np.empty(0, np.int64)
    no_counters = np.empty((0, 3), np.int64)

    def part(a, b):
        _all_rays(a, b, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, offsets, no_count, out_prim,
                  out_t, no_counters)
    run_in_threads(part, O.shape[0], min_rows=RAY_CHUNK)


#: The entry points are Python: each runs one serial chunk kernel over one contiguous range of rays per
#: thread (:func:`spacetrees._config.run_in_threads`, the static split a ``prange`` makes), so the k-d
#: tree compiles no ``prange`` kernel. (closest takes the two-lane walk for incoherent rays; count and
#: fill share the ``ALL`` walk.)
query = queries.by_mode(closest, any_hit, count, fill)
