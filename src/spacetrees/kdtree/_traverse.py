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
(one shared origin) and rays needing the exact split walk one ray at a time.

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
from numba import prange

from .._config import RAY_CHUNK, inline_kernel, kernel, parallel_kernel
from .._kernels.floats import EPS as _EPS, INF, t_err, widen
from .._kernels.hits import MAILBOX, closer, mailbox_seen, push_hit, unique_hits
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
        mbox[:] = -1
    return ok, fast, tmin, tmax, tn, tf, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz


@inline_kernel
def _leaf_closest(node, nodes, tris, prim_ids, mbox, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax,
                  best_t, best_p, bu, bv):
    """The triangles of leaf ``node`` against the best hit so far (mailboxed).

    Returns ``(tmax, best_t, best_p, bu, bv, tests, skips)``.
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
            if closer(t, p, best_t, best_p):
                best_t = t
                best_p = p
                bu = u
                bv = v
                tmax = t
    return tmax, best_t, best_p, bu, bv, tests, skips


@inline_kernel
def _resume(sp, best_t, slack, stack, stack_t0, stack_t1):
    """Pop to the nearest pending node that may hold a closer hit: once the best hit lies (safely)
    inside the current leaf's interval, every pending node starts beyond it and the walk stops. (Not
    tested against the leaf's own interval: a ray lying in a splitting plane visits both sides over
    the same interval.) Returns ``(found, node, tn, tf, sp)``."""
    wt = widen(best_t, slack)
    while sp > 0:
        sp -= 1
        if stack_t0[sp] <= wt:
            return True, stack[sp], stack_t0[sp], stack_t1[sp], sp
    return False, 0, 0.0, 0.0, 0


@inline_kernel
def _closest_one(i, box, empty, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, stack, stack_t0,
                 stack_t1, mbox, rv, out_t, out_prim, out_u, out_v, counters, want):
    """Closest hit of ray ``i`` walked alone (branchy steps, the exact split where needed)."""
    best_t = INF
    best_p = -1
    bu = 0.0
    bv = 0.0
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
            tmax, best_t, best_p, bu, bv, nt, ns = _leaf_closest(node, nodes, tris, prim_ids, mbox, okx, oky,
                                                                 okz, kx, ky, kz, sx, sy, sz, tmin, tmax, best_t,
                                                                 best_p, bu, bv)
            tests += nt
            skips += ns
        ok, node, tn, tf, sp = _resume(sp, best_t, slack, stack, stack_t0, stack_t1)
    out_t[i] = best_t
    out_prim[i] = best_p
    out_u[i] = bu
    out_v[i] = bv
    if want:
        counters[i, 0] = visits
        counters[i, 1] = tests
        counters[i, 2] = skips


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
def _lane_finish(fs, ks, out_t, out_prim, out_u, out_v, counters, want):
    i = ks[7]
    out_t[i] = fs[2]
    out_prim[i] = ks[3]
    out_u[i] = fs[3]
    out_v[i] = fs[4]
    if want:
        counters[i, 0] = ks[4]
        counters[i, 1] = ks[5]
        counters[i, 2] = ks[6]


@inline_kernel
def _lane_advance(node, tn, tf, sp, nodes, splits, tris, prim_ids, rv, fs, ks, mbox, stack, stack_t0,
                  stack_t1):
    """One step of a lane: an interior node (branch-free near/far choice, no exact-split branch, which
    would turn the selects back into branches: lanes only take rays whose every axis passes
    :func:`_fast_axis`), or a leaf and the resume rule. Returns ``(node, tn, tf, sp, live)``; ``live``
    is False once the ray is done."""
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
        tmax, best_t, best_p, bu, bv, nt, ns = _leaf_closest(node, nodes, tris, prim_ids, mbox, fs[9], fs[10],
                                                             fs[11], ks[0], ks[1], ks[2], fs[6], fs[7], fs[8],
                                                             fs[0], fs[1], fs[2], ks[3], fs[3], fs[4])
        fs[1] = tmax
        fs[2] = best_t
        ks[3] = best_p
        fs[3] = bu
        fs[4] = bv
        ks[5] += nt
        ks[6] += ns
    found, node, tn, tf, sp = _resume(sp, fs[2], fs[5], stack, stack_t0, stack_t1)
    return node, tn, tf, sp, found


@inline_kernel
def _shared_origin(O, start, end):
    """True when rays ``start:end`` share one origin (a pinhole camera's chunk of rays)."""
    for i in range(start + 1, end):
        if O[i, 0] != O[start, 0] or O[i, 1] != O[start, 1] or O[i, 2] != O[start, 2]:
            return False
    return True


@inline_kernel
def _lanes_chunk(start, end, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u,
                 out_v, counters, want, empty, scale, single):
    """Closest hits of rays ``start:end`` walked in two lanes; the rays left to the one-ray walk (an axis
    needing the exact split) are flagged in ``single``."""
    stack = np.empty((2, STACK_SIZE), np.int64)
    stack_t0 = np.empty((2, STACK_SIZE))
    stack_t1 = np.empty((2, STACK_SIZE))
    mbox = np.empty((2, MAILBOX), np.int64)
    rv = np.empty((2, 12))
    fs = np.empty((2, 12))
    ks = np.empty((2, 8), np.int64)
    # one set of row views per lane, made once per chunk
    st0, sa0, sb0, mb0, rv0, fs0, ks0 = stack[0], stack_t0[0], stack_t1[0], mbox[0], rv[0], fs[0], ks[0]
    st1, sa1, sb1, mb1, rv1, fs1, ks1 = stack[1], stack_t0[1], stack_t1[1], mbox[1], rv[1], fs[1], ks[1]
    single[start:end] = False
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
        while not live0 and nxt < end:
            state, tn0, tf0 = _lane_start(nxt, box, empty, O, D, TMIN, TMAX, scale, rv0, fs0, ks0, mb0)
            live0 = state == 1
            n0 = 0
            sp0 = 0
            if state == 0:
                _lane_finish(fs0, ks0, out_t, out_prim, out_u, out_v, counters, want)
            elif state == 2:
                single[nxt] = True
            nxt += 1
        while not live1 and nxt < end:
            state, tn1, tf1 = _lane_start(nxt, box, empty, O, D, TMIN, TMAX, scale, rv1, fs1, ks1, mb1)
            live1 = state == 1
            n1 = 0
            sp1 = 0
            if state == 0:
                _lane_finish(fs1, ks1, out_t, out_prim, out_u, out_v, counters, want)
            elif state == 2:
                single[nxt] = True
            nxt += 1
        if not (live0 or live1):
            break
        if live0:
            n0, tn0, tf0, sp0, live0 = _lane_advance(n0, tn0, tf0, sp0, nodes, splits, tris, prim_ids, rv0, fs0,
                                                     ks0, mb0, st0, sa0, sb0)
            if not live0:
                _lane_finish(fs0, ks0, out_t, out_prim, out_u, out_v, counters, want)
        if live1:
            n1, tn1, tf1, sp1, live1 = _lane_advance(n1, tn1, tf1, sp1, nodes, splits, tris, prim_ids, rv1, fs1,
                                                     ks1, mb1, st1, sa1, sb1)
            if not live1:
                _lane_finish(fs1, ks1, out_t, out_prim, out_u, out_v, counters, want)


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

    Two compiled passes (each smaller to compile than one kernel holding both walks): the two-lane
    walk, which flags the rays it leaves, then the one-ray walk over the flagged rays. The two-lane
    walk takes ~55 s to compile; it is compiled for float32 triangles only (the default storage,
    the one benchmarked), and a tree storing float64 triangles walks every ray alone.
    """
    if tris.dtype == np.float32:
        single = np.empty(O.shape[0], np.bool_)
        _closest_lanes(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v,
                       counters, single)
    else:
        single = np.ones(O.shape[0], np.bool_)
    _closest_single(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters,
                    single)


@parallel_kernel
def _closest_lanes(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters,
                   single):
    n = O.shape[0]
    want = counters.shape[0] > 0
    empty = nodes.shape[0] == 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(box)
    for c in prange(n_chunks):
        start = c * RAY_CHUNK
        end = min(n, start + RAY_CHUNK)
        if _shared_origin(O, start, end):
            single[start:end] = True  # coherent: the one-ray walk, no lane scratch allocated
        else:
            _lanes_chunk(start, end, box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u,
                         out_v, counters, want, empty, scale, single)


@parallel_kernel
def _closest_single(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v,
                    counters, single):
    n = O.shape[0]
    want = counters.shape[0] > 0
    empty = nodes.shape[0] == 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(box)
    for c in prange(n_chunks):
        start = c * RAY_CHUNK
        end = min(n, start + RAY_CHUNK)
        flagged = False
        for i in range(start, end):
            if single[i]:
                flagged = True
                break
        if not flagged:
            continue  # (no scratch allocated for a chunk the lanes finished)
        stack = np.empty(STACK_SIZE, np.int64)
        stack_t0 = np.empty(STACK_SIZE)
        stack_t1 = np.empty(STACK_SIZE)
        mbox = np.empty(MAILBOX, np.int64)
        rv = np.empty(12)
        for i in range(start, end):
            if single[i]:
                _closest_one(i, box, empty, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, scale, stack, stack_t0,
                             stack_t1, mbox, rv, out_t, out_prim, out_u, out_v, counters, want)


@parallel_kernel
def any_hit(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_prim, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    empty = nodes.shape[0] == 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(box)
    for c in prange(n_chunks):
        stack = np.empty(STACK_SIZE, np.int64)
        stack_t0 = np.empty(STACK_SIZE)
        stack_t1 = np.empty(STACK_SIZE)
        mbox = np.empty(MAILBOX, np.int64)
        rv = np.empty(12)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            found_p = -1
            visits = 0
            tests = 0
            skips = 0
            ok, _, tmin, tmax, tn, tf, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz = _start(
                i, box, empty, O, D, TMIN, TMAX, scale, rv, mbox)
            node = 0
            sp = 0
            while ok:
                node, tn, tf, sp, vis, live = _descend(nodes, splits, node, rv, tn, tf, stack, stack_t0,
                                                       stack_t1, sp)
                visits += vis
                if live:
                    visits += 1
                    cnt = -1 - np.int64(nodes[np.uint64(2 * node + 1)])
                    first = np.int64(nodes[np.uint64(2 * node)])
                    for j in range(first, first + cnt):
                        if mailbox_seen(mbox, prim_ids[j]):
                            skips += 1
                            continue
                        tests += 1
                        t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                        if t < INF:
                            found_p = prim_ids[j]
                            break
                    if found_p >= 0:
                        break
                if sp == 0:
                    break
                sp -= 1
                node = stack[sp]
                tn = stack_t0[sp]
                tf = stack_t1[sp]
            out_prim[i] = found_p
            if want:
                counters[i, 0] = visits
                counters[i, 1] = tests
                counters[i, 2] = skips


@kernel
def _walk_all(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, i, scale, stack, stack_t0, stack_t1,
              mbox, rv, buf_p, buf_t):
    """Every hit of ray ``i`` in ``[tmin, tmax]``, de-duplicated and sorted by ``(t, prim)`` in the buffers.

    Returns ``(nh, buf_p, buf_t, visits, tests, skips)`` (the buffers may have been reallocated).
    """
    visits = 0
    tests = 0
    skips = 0
    nh = 0
    ok, _, tmin, tmax, tn, tf, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz = _start(
        i, box, nodes.shape[0] == 0, O, D, TMIN, TMAX, scale, rv, mbox)
    node = 0
    sp = 0
    while ok:
        node, tn, tf, sp, vis, live = _descend(nodes, splits, node, rv, tn, tf, stack, stack_t0, stack_t1, sp)
        visits += vis
        if live:
            visits += 1
            cnt = -1 - np.int64(nodes[np.uint64(2 * node + 1)])
            first = np.int64(nodes[np.uint64(2 * node)])
            for j in range(first, first + cnt):
                if mailbox_seen(mbox, prim_ids[j]):
                    skips += 1
                    continue
                tests += 1
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                if t < INF:
                    buf_p, buf_t = push_hit(buf_p, buf_t, nh, prim_ids[j], t)
                    nh += 1
        if sp == 0:
            break
        sp -= 1
        node = stack[sp]
        tn = stack_t0[sp]
        tf = stack_t1[sp]
    nh = unique_hits(buf_p, buf_t, nh)
    return nh, buf_p, buf_t, visits, tests, skips


@parallel_kernel
def count(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, out_count, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(box)
    for c in prange(n_chunks):
        stack = np.empty(STACK_SIZE, np.int64)
        stack_t0 = np.empty(STACK_SIZE)
        stack_t1 = np.empty(STACK_SIZE)
        mbox = np.empty(MAILBOX, np.int64)
        rv = np.empty(12)
        buf_p = np.empty(64, np.int64)
        buf_t = np.empty(64)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            nh, buf_p, buf_t, vis, tests, skips = _walk_all(box, nodes, splits, tris, prim_ids, O, D, TMIN,
                                                            TMAX, i, scale, stack, stack_t0, stack_t1, mbox,
                                                            rv, buf_p, buf_t)
            out_count[i] = nh
            if want:
                counters[i, 0] = vis
                counters[i, 1] = tests
                counters[i, 2] = skips


@parallel_kernel
def fill(box, nodes, splits, tris, prim_ids, O, D, TMIN, TMAX, offsets, out_prim, out_t):
    n = O.shape[0]
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(box)
    for c in prange(n_chunks):
        stack = np.empty(STACK_SIZE, np.int64)
        stack_t0 = np.empty(STACK_SIZE)
        stack_t1 = np.empty(STACK_SIZE)
        mbox = np.empty(MAILBOX, np.int64)
        rv = np.empty(12)
        buf_p = np.empty(64, np.int64)
        buf_t = np.empty(64)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            if offsets[i + 1] > offsets[i]:
                nh, buf_p, buf_t, vis, tests, skips = _walk_all(box, nodes, splits, tris, prim_ids, O, D,
                                                                TMIN, TMAX, i, scale, stack, stack_t0, stack_t1,
                                                                mbox, rv, buf_p, buf_t)
                k = min(nh, offsets[i + 1] - offsets[i])
                for q in range(k):
                    out_prim[offsets[i] + q] = buf_p[q]
                    out_t[offsets[i] + q] = buf_t[q]
