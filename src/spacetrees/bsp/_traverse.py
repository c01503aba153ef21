"""Ray traversal of the BSP tree: front to back along the ray's t-interval.

At a node with plane ``s(x) = n.x + D`` the ray's interval ``[ta, tb]`` is cut where ``s = -E`` and
``s = +E`` (``E`` = the build's plane half-thickness plus the rounding slack of ``s`` at the ray's
origin): the front child (fragments with every vertex at ``s >= -eps``) gets the part with
``s >= -E``, the back child the part with ``s <= E``, and the node's own (coplanar) fragments the
part with ``|s| <= E``; the near child is visited first, the far one is pushed with its interval and
skipped on pop when the best hit lies before it (Naylor and Thibault's ray/BSP traversal; Havran,
"Heuristic Ray Shooting Algorithms", 2000, ch. 4). Every cut is widened by the ray's rounding slack
in the safe direction, so the traversal is conservative.

Fragments are tested as the *original* triangles of the polygon they were cut from (one triangle,
or the coplanar triangles merged into it) with the shared watertight test over the ray's whole
interval, so ``t, u, v`` equal brute's exactly; a polygon split into several fragments is tested once
per ray (a mailbox per thread's range of rays, one stamp per polygon, stamped with the ray index). Testing all of a
polygon's triangles at any of its fragments only finds real hits earlier, so the front-to-back stop
rule stays exact.

The drawing orders (:func:`draw_order`) are the in-order walk of Fuchs, Kedem and Naylor: at each
node the eye's side of the plane picks the farther child first (back to front) or the nearer one
(front to back). Its steps (:func:`walk_stack`, :func:`walk_pop`, :func:`push_node`,
:func:`node_fragment`) are also the walk of the painter (:mod:`spacetrees.painter`).
"""

from __future__ import annotations

import numpy as np

from .._kernels import queries
from .._config import RAY_CHUNK, inline_kernel, kernel, run_in_threads
from .._kernels.floats import EPS as _EPS, GAMMA3, INF, widen
from .._kernels.hits import closer, no_hit, sort_hits
from .._kernels.queries import ANY, CLOSEST, COUNT, FILL, count_work, record
from .._kernels.rays import ray_begin, ray_watertight
from .._kernels.triangles import tri_hit
from .._kernels.volumes import ray_interval_box

@kernel
def _lower(t, slack):
    if t > -INF and t < INF:
        return t - abs(t) * (2.0 * GAMMA3) - slack
    return t


@kernel
def _upper(t, slack):
    if t > -INF and t < INF:
        return t + abs(t) * (2.0 * GAMMA3) + slack
    return t


@inline_kernel
def _take(t, u, v, p, mode, best_t, best_p, bu, bv, tmax, hits, out_prim, out_t, offset):
    """Record a hit ``(t, u, v)`` on scene prim ``p`` for ``mode``; returns the updated
    ``(best_t, best_p, bu, bv, tmax, hits, stop)`` (``stop``: an any-hit query is answered)."""
    if mode == CLOSEST:
        if closer(t, p, best_t, best_p):
            return t, p, u, v, t, hits, False
    elif mode == ANY:
        return t, p, bu, bv, tmax, hits, True
    else:
        if mode == FILL:
            out_prim[offset + hits] = p
            out_t[offset + hits] = t
        hits += 1
    return best_t, best_p, bu, bv, tmax, hits, False


@kernel
def _walk(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params, O, D,
          TMIN, TMAX, i, mode, stack_n, stack_a, stack_b, mail, out_prim, out_t, offset):
    """One ray through the tree. Returns ``(best_t, best_p, u, v, hits, visits, tests, skips)``."""
    best_t, best_p, bu, bv, hits, visits, tests, skips = no_hit()
    scale = params[1]
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
    if bounds.shape[0] == 0 or not (tmin <= tmax):
        return best_t, best_p, bu, bv, hits, visits, tests, skips
    lo = (np.float64(bounds[0, 0]), np.float64(bounds[0, 1]), np.float64(bounds[0, 2]))
    hi = (np.float64(bounds[0, 3]), np.float64(bounds[0, 4]), np.float64(bounds[0, 5]))
    visits += 1
    ok, t0, t1 = ray_interval_box(lo, hi, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    if not ok:
        return best_t, best_p, bu, bv, hits, visits, tests, skips
    omag = max(abs(ox), max(abs(oy), abs(oz)))
    E = params[0] + 64.0 * _EPS * (3.0 * omag + 2.0 * scale)
    kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
    # triangles kept out of the tree: tested by every ray
    for q in range(loose.shape[0]):
        row = loose[q]
        tests += 1
        t, u, v = tri_hit(tris, row, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
        if t < INF:
            best_t, best_p, bu, bv, tmax, hits, stop = _take(t, u, v, prim_ids[row], mode, best_t, best_p, bu, bv,
                                                             tmax, hits, out_prim, out_t, offset)
            if stop:
                return best_t, best_p, bu, bv, hits, visits, tests, skips
    if planes.shape[0] == 0:
        return best_t, best_p, bu, bv, hits, visits, tests, skips
    node = 0
    ta = max(tmin, _lower(t0, slack))
    tb = t1
    sp = 0
    while True:
        visits += 1
        a = planes[node, 0]
        b = planes[node, 1]
        c = planes[node, 2]
        d = planes[node, 3]
        s0 = a * ox + b * oy + c * oz + d
        sd = a * dx + b * dy + c * dz
        if sd == 0.0:
            inside_f = s0 >= -E
            inside_b = s0 <= E
            f_lo = ta if inside_f else INF
            f_hi = tb if inside_f else -INF
            b_lo = ta if inside_b else INF
            b_hi = tb if inside_b else -INF
            on = inside_f and inside_b
            n_lo = ta if on else INF
            n_hi = tb if on else -INF
            front_near = s0 > 0.0
        else:
            tA = (-E - s0) / sd
            tB = (E - s0) / sd
            if sd > 0.0:
                f_lo = max(ta, _lower(tA, slack))
                f_hi = tb
                b_lo = ta
                b_hi = min(tb, _upper(tB, slack))
                n_lo = f_lo
                n_hi = b_hi
                front_near = False
            else:
                f_lo = ta
                f_hi = min(tb, _upper(tA, slack))
                b_lo = max(ta, _lower(tB, slack))
                b_hi = tb
                n_lo = b_lo
                n_hi = f_hi
                front_near = True
        limit = widen(best_t, slack) if mode == CLOSEST else INF
        if n_lo <= n_hi and n_lo <= limit:
            first = node_polys[node, 0]
            last = first + node_polys[node, 1] + node_polys[node, 2]
            for f in range(first, last):
                poly = frag_src[f]
                if mail[poly] == i:
                    skips += 1
                    continue
                mail[poly] = i
                for qt in range(poly_toff[poly], poly_toff[poly + 1]):
                    row = poly_tris[qt]
                    tests += 1
                    t, u, v = tri_hit(tris, row, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                    if t < INF:
                        best_t, best_p, bu, bv, tmax, hits, stop = _take(t, u, v, prim_ids[row], mode, best_t, best_p,
                                                                         bu, bv, tmax, hits, out_prim, out_t, offset)
                        if stop:
                            return best_t, best_p, bu, bv, hits, visits, tests, skips
            limit = widen(best_t, slack) if mode == CLOSEST else INF
        ch_f = children[node, 0]
        ch_b = children[node, 1]
        go_f = ch_f >= 0 and f_lo <= f_hi and f_lo <= limit
        go_b = ch_b >= 0 and b_lo <= b_hi and b_lo <= limit
        if go_f and go_b:
            if front_near:
                stack_n[sp] = ch_b
                stack_a[sp] = b_lo
                stack_b[sp] = b_hi
                node = ch_f
                ta = f_lo
                tb = f_hi
            else:
                stack_n[sp] = ch_f
                stack_a[sp] = f_lo
                stack_b[sp] = f_hi
                node = ch_b
                ta = b_lo
                tb = b_hi
            sp += 1
            continue
        if go_f:
            node = ch_f
            ta = f_lo
            tb = f_hi
            continue
        if go_b:
            node = ch_b
            ta = b_lo
            tb = b_hi
            continue
        found = False
        while sp > 0:
            sp -= 1
            if mode != CLOSEST or stack_a[sp] <= widen(best_t, slack):
                node = stack_n[sp]
                ta = stack_a[sp]
                tb = stack_b[sp]
                found = True
                break
        if not found:
            break
    return best_t, best_p, bu, bv, hits, visits, tests, skips


@kernel
def _chunk(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params, O, D,
           TMIN, TMAX, start, end, mode, out_t, out_prim, out_u, out_v, out_count, counters, offsets):
    """Rays ``start:end`` (one thread's range), with the range's traversal stack and polygon mailbox,
    writing what ``mode`` asks for: ``out_t, out_prim, out_u, out_v`` (``CLOSEST``), ``out_prim``
    (``ANY``), ``out_count`` (``COUNT``), or every hit of ray ``i`` into
    ``out_prim, out_t[offsets[i]:offsets[i+1]]``, sorted (``FILL``); ``counters`` when non-empty."""
    size = int(params[2]) + 2
    stack_n = np.empty(size, np.int64)
    stack_a = np.empty(size)
    stack_b = np.empty(size)
    mail = np.full(poly_toff.shape[0] - 1, -1, np.int64)
    fill_p = out_prim if mode == FILL else np.empty(0, np.int64)
    fill_t = out_t if mode == FILL else np.empty(0)
    for i in range(start, end):
        off = 0
        if mode == FILL:
            off = offsets[i]
            if not offsets[i + 1] > off:
                continue
        t, p, u, v, h, vis, tst, skp = _walk(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris,
                                             prim_ids, bounds, loose, params, O, D, TMIN, TMAX, i, mode, stack_n,
                                             stack_a, stack_b, mail, fill_p, fill_t, off)
        if mode == FILL:
            sort_hits(out_t, out_prim, off, offsets[i + 1])
            continue
        record(mode, i, t, p, u, v, h, out_t, out_count if mode == COUNT else out_prim, out_u, out_v)
        count_work(counters, i, vis, tst, skp)


# The four kernels of the Accelerator interface, each :func:`_chunk` for one mode (a constant there, so
# the query has its own compiled walk) over a range of rays, with empty arrays for the outputs the mode
# does not write. They are serial: :func:`_run` gives each thread one contiguous range of rays (the
# static split a ``prange`` makes; one mailbox of one stamp per polygon per thread), so the BSP tree
# compiles no ``prange`` kernel.


@kernel
def _closest(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params,
             O, D, TMIN, TMAX, start, end, out_t, out_prim, out_u, out_v, counters):
    _chunk(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params, O, D,
           TMIN, TMAX, start, end, CLOSEST, out_t, out_prim, out_u, out_v, np.empty(0, np.int64), counters,
           np.empty(0, np.int64))


@kernel
def _any_hit(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params,
             O, D, TMIN, TMAX, start, end, out_prim, counters):
    none = np.empty(0)
    _chunk(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params, O, D,
           TMIN, TMAX, start, end, ANY, none, out_prim, none, none, np.empty(0, np.int64), counters,
           np.empty(0, np.int64))


@kernel
def _count(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params,
           O, D, TMIN, TMAX, start, end, out_count, counters):
    none = np.empty(0)
    _chunk(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params, O, D,
           TMIN, TMAX, start, end, COUNT, none, np.empty(0, np.int64), none, none, out_count, counters,
           np.empty(0, np.int64))


@kernel
def _fill(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params,
          O, D, TMIN, TMAX, start, end, offsets, out_prim, out_t):
    none = np.empty(0)
    _chunk(planes, children, node_polys, frag_src, poly_toff, poly_tris, tris, prim_ids, bounds, loose, params, O, D,
           TMIN, TMAX, start, end, FILL, out_t, out_prim, none, none, np.empty(0, np.int64), np.empty((0, 3), np.int64),
           offsets)


def _run(kernel_fn, *args):
    """``kernel_fn(*layout, O, D, TMIN, TMAX, start, end, *outputs)`` over the rays, one range per thread."""
    layout_rays, outputs = args[:15], args[15:]
    run_in_threads(lambda a, b: kernel_fn(*layout_rays, a, b, *outputs), args[11].shape[0], min_rows=RAY_CHUNK)


def closest(*args):
    """Closest hits: ``(*layout, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters)``."""
    _run(_closest, *args)


def any_hit(*args):
    """Any hit: ``(*layout, O, D, TMIN, TMAX, out_prim, counters)``."""
    _run(_any_hit, *args)


def count(*args):
    """Hit counts: ``(*layout, O, D, TMIN, TMAX, out_count, counters)``."""
    _run(_count, *args)


def fill(*args):
    """Every hit: ``(*layout, O, D, TMIN, TMAX, offsets, out_prim, out_t)``."""
    _run(_fill, *args)


#: (For the BSP walk a run-time mode made any-hit ~10% and count/fill ~5% slower on the teapot.)
query = queries.by_mode(closest, any_hit, count, fill)


# The drawing orders of the painter's algorithm: the in-order walk of Fuchs, Kedem and Naylor.


@kernel
def eye_side(planes, node, cam):
    """``s(eye) = A x + B y + C z + D`` of node ``node``'s plane at the eye ``cam[:3]``."""
    return planes[node, 0] * cam[0] + planes[node, 1] * cam[1] + planes[node, 2] * cam[2] + planes[node, 3]


@inline_kernel
def push_node(children, node, s, front_to_back, stack, sp):
    """Push the in-order visit of ``node`` (Fuchs, Kedem and Naylor): its children and, between them,
    the entry ``-node - 1`` for its own fragments, so that the farther child from the eye (on the
    side of the node's plane opposite to ``s``, the node's :func:`eye_side`) pops first, or the
    nearer one when ``front_to_back``; returns the new stack size."""
    near = children[node, 0] if s >= 0.0 else children[node, 1]
    far = children[node, 1] if s >= 0.0 else children[node, 0]
    first = far if front_to_back else near
    last = near if front_to_back else far
    if first >= 0:
        stack[sp] = first
        sp += 1
    stack[sp] = -node - 1
    sp += 1
    if last >= 0:
        stack[sp] = last
        sp += 1
    return sp


@inline_kernel
def walk_stack(depth):
    """The explicit stack of the in-order walk of a tree of ``depth`` levels, holding the root:
    ``(stack, size)``."""
    stack = np.empty(2 * depth + 8, np.int64)
    stack[0] = 0
    return stack, 1


@inline_kernel
def walk_pop(planes, cam, stack, sp):
    """Pop the walk's next entry: ``(node, own, s, sp)``, ``own`` True for the node's own fragments
    (entry ``-node - 1``, see :func:`push_node`), False for its subtree, and ``s`` the node's
    :func:`eye_side`."""
    sp -= 1
    e = stack[sp]
    node = -e - 1 if e < 0 else e
    return node, e < 0, eye_side(planes, node, cam), sp


@inline_kernel
def node_fragment(node_polys, node, q, s, front_to_back):
    """The ``q``-th fragment of ``node`` in drawing order (reversed when ``front_to_back``) and whether
    it faces the eye, ``s`` being :func:`eye_side` (fragments facing like the plane's normal face an
    eye with ``s > 0``, the others an eye with ``s < 0``): ``(f, facing)``."""
    first = node_polys[node, 0]
    ns = node_polys[node, 1]
    cnt = ns + node_polys[node, 2]
    f = first + (cnt - 1 - q if front_to_back else q)
    facing = s > 0.0 if f < first + ns else s < 0.0
    return f, facing


@kernel
def draw_order(planes, children, node_polys, eye, front_to_back, cull, depth):
    """Fragment indices in back-to-front (or front-to-back) order for a viewpoint.

    Parameters
    ----------
    planes, children, node_polys
        The tree (see :class:`spacetrees.bsp.BSPLayout`).
    eye : (3,) float64
        Viewpoint.
    front_to_back : bool
        Nearer child first (and the node's fragments in reverse), else farther child first.
    cull : bool
        Leave out fragments facing away from the viewpoint (and all those whose plane contains it).
    depth : int
        Tree depth (sizes the explicit stack).

    Returns
    -------
    (F',) int64
    """
    cam = np.zeros(3)
    cam[0] = eye[0]
    cam[1] = eye[1]
    cam[2] = eye[2]
    total = 0
    for node in range(node_polys.shape[0]):
        total += node_polys[node, 1] + node_polys[node, 2]
    out = np.empty(total, np.int64)
    n_out = 0
    if planes.shape[0] == 0:
        return out[:0]
    stack, sp = walk_stack(depth)
    while sp > 0:
        node, own, s, sp = walk_pop(planes, cam, stack, sp)
        if own:
            for q in range(node_polys[node, 1] + node_polys[node, 2]):
                f, facing = node_fragment(node_polys, node, q, s, front_to_back)
                if cull and not facing:
                    continue
                out[n_out] = f
                n_out += 1
            continue
        sp = push_node(children, node, s, front_to_back, stack, sp)
    return out[:n_out]
