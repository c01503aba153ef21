"""Packet traversal of the BVH4 float32 rows for coherent rays (``kernel="simd"``).

``P`` rays (:data:`P` = 8, one AVX2 register of float32 lanes) walk the tree together: at each row the
``W = 4`` child boxes are each tested against every active ray of the packet at once
(:func:`spacetrees._kernels.simd.packet_box8`: the slab test SIMD over the rays, with the one-ray walk's
float32 arithmetic lane for lane), a child is visited when any active ray hits it, nearest first by the
smallest entry distance of its rays, and the packet's active mask shrinks to the rays that hit it
(Wald, Slusallek, Benthin and Wagner, "Interactive Rendering with Coherent Ray Tracing", Computer
Graphics Forum 20(3), 2001; the hybrid switch to single rays of Benthin, Wald, Woop, Ernst and Mark,
"Combining Single and Packet-Ray Tracing for Arbitrary Ray Distributions on the Intel MIC
Architecture", IEEE TVCG 18(9), 2012, as Embree's hybrid kernels do). Every ray keeps its own interval:
a nearer hit shrinks its far limit, and a popped subtree starting beyond every ray's limit is skipped.
Triangles are tested by the float64 watertight test of every walk, SIMD over the packet's active rays
when they share its axis permutation (:func:`spacetrees._kernels.simd.packet_tri8`: :func:`tri_hit`'s
arithmetic lane for lane), else one ray at a time (:func:`tri_hit`; always for scenes with spheres), so
hits (``t``, triangle, ``u``, ``v``) are exactly the one-ray and scalar walks'.

Which path a packet takes is decided per packet (``P`` consecutive rays in the caller's order, which
for camera rays is a run of pixels of one image row) by a cheap coherence test
(:func:`_coherent`): all directions in one octant, within a cone about the first ray's, and origins
close together relative to the scene. Incoherent packets, and the rays of a packet still active where
fewer than ``min_lanes`` of them reach a subtree, are walked one ray at a time by the one-ray SIMD
walk (:func:`._traverse_simd.walk_from`), from that subtree. Callers never choose: ``kernel="simd"``
always runs this kernel, and :attr:`spacetrees.bvh.BVH.last_paths` says how many rays took which path.

The conservative float32 set-up (outward-rounded rows, far distance widened by ``1 + 2 gamma(3)``,
per-ray pad, rays that do not fit float32 answered by the scalar walk) is the one-ray SIMD walk's
(:mod:`._traverse_simd`). Only ``CLOSEST`` and ``ANY`` use it; ``COUNT`` and ``FILL`` go to
:func:`._traverse.query`.

Compilation: one kernel (:func:`_chunks`, a :func:`spacetrees._config.chunk_kernel`) for every mode and
coherence policy (run-time values), run in Python threads over interleaved chunks of rays (``nogil``).
The same body under a ``prange`` loop, or called from one (whose module optimises the callee's code
again), compiled slower: 166-173 s against 137 s (load 5, the latter beside another compile); bit counts
and lowest bits are intrinsics (``ctpop``, ``cttz``), not inlined functions, which halved the IR-level
inlining pass, the largest part of the compile (48 s to 25 s).
"""

from __future__ import annotations

import numba
import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

from .._config import RAY_CHUNK, chunk_kernel, inline_kernel
from .._kernels.floats import INF, widen
from .._kernels.hits import closer, take_closer
from .._kernels.queries import ANY, CLOSEST, count_work, record
from .._kernels.simd import (PACKET_ROWS, RIX, RIY, RIZ, RPAD, RTLIM, RTMIN, RX, RY, RZ, USE_SIMD, LOKX, LOKY, LOKZ,
                             LSLACK, LSX, LSY, LSZ, LTMAX, LTMIN, packet_box8, packet_box8_scalar, packet_tri8,
                             packet_tri8_scalar, popcount)
from .._kernels.triangles import has_spheres, tri_hit
from . import _traverse
from ._traverse_simd import _down32, _fits, _limit, _ray_start, _up32, ray_pad, walk_from

W = _traverse.WIDTH

STACK_SIZE = _traverse.STACK_SIZE
#: Rays per packet (float32 lanes of the packet node test).
P = 8
_box = packet_box8 if USE_SIMD else packet_box8_scalar
_tri = packet_tri8 if USE_SIMD else packet_tri8_scalar

#: Path codes per ray (:func:`query`'s ``paths``): the one-ray SIMD walk, a packet, the scalar walk (a
#: ray of a packet counts under the packet's path even where it misses the root box).
ONE_RAY, PACKET, SCALAR = 0, 2, 1

# float64 lane state (rows of ``L``, one column per ray of the packet)
# (the first nine are the rows :func:`spacetrees._kernels.simd.packet_tri8` reads)
_TMIN, _TMAX, _SLACK, _OKX, _OKY, _OKZ, _SX, _SY, _SZ = LTMIN, LTMAX, LSLACK, LOKX, LOKY, LOKZ, LSX, LSY, LSZ
_BT, _BU, _BV, _DX, _DY, _DZ = range(9, 15)
_L_ROWS = 15
# integer lane state (rows of ``K``)
_KX, _KY, _KZ, _NX, _NY, _NZ, _BP, _VIS, _TST = range(9)
_K_ROWS = 9

#: Coherence policy (:func:`policy`): ``(min_lanes, cos_min, spread, simd_tri)``. ``auto``: packets of
#: rays in a cone of about 8 degrees, origins within 1/64 of the scene's extent, finishing subtrees
#: reached by fewer than 2 of the 8 rays one ray at a time (2 measured best of 1-4 on camera rays), leaves tested SIMD over the rays
#: (:func:`spacetrees._kernels.simd.packet_tri8`) when the packet's rays share the watertight test's axis
#: permutation and the scene has no spheres; ``auto_scalar_tri``: the same with leaves tested one ray at a
#: time (for measuring); ``off``: the one-ray walk only; ``always``: every packet (for tests: the packet
#: path on any ray set); ``always_scalar_tri``.
POLICIES = {"auto": (2, 0.99, 1.0 / 64, 1), "auto_scalar_tri": (2, 0.99, 1.0 / 64, 0), "off": (P + 1, 2.0, 0.0, 0),
            "always": (1, -2.0, np.inf, 1), "always_scalar_tri": (1, -2.0, np.inf, 0)}


def policy(name):
    """The run-time parameters of coherence policy ``name`` (see :data:`POLICIES`)."""
    return POLICIES[name]


@inline_kernel
def _coherent(L, K, root_mask, cos_min):
    """The per-packet direction test: every ray of ``root_mask`` has the first one's direction signs
    (near planes) and a direction within ``acos(cos_min)`` of the first one's."""
    f = trailing_zeros(root_mask)
    dx0 = L[_DX, f]
    dy0 = L[_DY, f]
    dz0 = L[_DZ, f]
    n0 = np.sqrt(dx0 * dx0 + dy0 * dy0 + dz0 * dz0)
    m = root_mask
    while m != 0:
        k = trailing_zeros(m)
        m &= m - 1
        if K[_NX, k] != K[_NX, f] or K[_NY, k] != K[_NY, f] or K[_NZ, k] != K[_NZ, f]:
            return False
        dx = L[_DX, k]
        dy = L[_DY, k]
        dz = L[_DZ, k]
        if dx * dx0 + dy * dy0 + dz * dz0 < cos_min * n0 * np.sqrt(dx * dx + dy * dy + dz * dz):
            return False
    return True


@inline_kernel
def _origins_close(R, root_mask, extent, spread):
    """The per-packet origin test: every origin of ``root_mask`` within ``spread * extent`` (max norm) of
    the first one's (``extent``: the largest side of the root box)."""
    f = trailing_zeros(root_mask)
    lim = spread * extent
    m = root_mask
    while m != 0:
        k = trailing_zeros(m)
        m &= m - 1
        for a in range(3):
            if not abs(np.float64(R[RX + a, k]) - np.float64(R[RX + a, f])) <= lim:
                return False
    return True


@inline_kernel
def _max_limit(R, live):
    """Largest padded far limit over the rays of ``live`` (float64): popped packet entries starting
    beyond it are skipped."""
    lim = -INF
    m = live
    while m != 0:
        k = trailing_zeros(m)
        m &= m - 1
        t = _limit(R[RTLIM, k], R[RPAD, k])
        if t > lim:
            lim = t
    return lim


@inline_kernel
def _setup_lane(root, O, D, TMIN, TMAX, i, k, scale, empty, R, L, K):
    """Fill lane ``k`` of the packet state from ray ``i``. Returns ``(fits, in_root)``."""
    (ok, tmin, tmax, ox, oy, oz, ix, iy, iz, nx, ny, nz, slack,
     kx, ky, kz, sx, sy, sz, okx, oky, okz) = _ray_start(root, O, D, TMIN, TMAX, i, scale, empty)
    K[_VIS, k] = 1 if (tmin <= tmax and not empty) else 0
    K[_TST, k] = 0
    L[_BT, k] = INF
    K[_BP, k] = -1
    L[_BU, k] = 0.0
    L[_BV, k] = 0.0
    if not (_fits(ox, ix) and _fits(oy, iy) and _fits(oz, iz)):
        return False, False
    L[_TMIN, k] = tmin
    L[_TMAX, k] = tmax
    L[_SLACK, k] = slack
    L[_OKX, k] = okx
    L[_OKY, k] = oky
    L[_OKZ, k] = okz
    L[_SX, k] = sx
    L[_SY, k] = sy
    L[_SZ, k] = sz
    L[_DX, k] = D[i, 0]
    L[_DY, k] = D[i, 1]
    L[_DZ, k] = D[i, 2]
    K[_KX, k] = kx
    K[_KY, k] = ky
    K[_KZ, k] = kz
    K[_NX, k] = nx
    K[_NY, k] = ny
    K[_NZ, k] = nz
    R[RX, k] = np.float32(ox)
    R[RY, k] = np.float32(oy)
    R[RZ, k] = np.float32(oz)
    R[RIX, k] = np.float32(ix)
    R[RIY, k] = np.float32(iy)
    R[RIZ, k] = np.float32(iz)
    R[RTMIN, k] = _down32(tmin)
    R[RTLIM, k] = _up32(widen(tmax, slack))
    R[RPAD, k] = ray_pad(ox, oy, oz, ix, iy, iz, slack)
    return True, ok


@inline_kernel
def _finish_lane(rows, refs32, tris, prim_ids, idx, cnt, mode, k, R, L, K, stack_i, stack_c, stack_t, tn, lanes):
    """Walk subtree ``(idx, cnt)`` for lane ``k`` alone (:func:`._traverse_simd.walk_from`) and store its
    new state. Returns True when the lane is done (``ANY``: a hit was found)."""
    best_t, best_p, bu, bv, tmax, visits, tests = walk_from(
        rows, refs32, tris, prim_ids, idx, cnt, mode,
        (L[_TMIN, k], L[_TMAX, k], L[_SLACK, k], K[_KX, k], K[_KY, k], K[_KZ, k], L[_SX, k], L[_SY, k], L[_SZ, k],
         L[_OKX, k], L[_OKY, k], L[_OKZ, k], K[_NX, k], K[_NY, k], K[_NZ, k]),
        (R[RX, k], R[RY, k], R[RZ, k], R[RIX, k], R[RIY, k], R[RIZ, k], R[RTMIN, k], R[RPAD, k]),
        (L[_BT, k], K[_BP, k], L[_BU, k], L[_BV, k], K[_VIS, k], K[_TST, k]), (stack_i, stack_c, stack_t, tn, lanes))
    L[_BT, k] = best_t
    K[_BP, k] = best_p
    L[_BU, k] = bu
    L[_BV, k] = bv
    L[_TMAX, k] = tmax
    K[_VIS, k] = visits
    K[_TST, k] = tests
    R[RTLIM, k] = _up32(widen(tmax, L[_SLACK, k]))
    return mode == ANY and best_t < INF


@inline_kernel
def _leaf(tris, prim_ids, idx, cnt, mode, m, uni, R, L, K, hits):
    """Test leaf ``tris[idx:idx+cnt]`` for every ray of ``m``: SIMD over the rays when ``uni`` (they share
    ``kx, ky, kz``; no sphere rows), else one ray at a time. Returns the rays that are done (``ANY``:
    found a hit)."""
    done = 0
    if uni:
        f = trailing_zeros(m)
        kx = K[_KX, f]
        ky = K[_KY, f]
        kz = K[_KZ, f]
        q = m
        while q != 0:
            k = trailing_zeros(q)
            q &= q - 1
            K[_TST, k] += cnt
        for j in range(idx, idx + cnt):
            hm = _tri(L, tris, j, kx, ky, kz, m, hits)
            while hm != 0:
                k = trailing_zeros(hm)
                hm &= hm - 1
                t = hits[0, k]
                p = prim_ids[j]
                if mode == CLOSEST:
                    if closer(t, p, L[_BT, k], K[_BP, k]):
                        L[_BT, k] = t
                        K[_BP, k] = p
                        L[_BU, k] = hits[1, k]
                        L[_BV, k] = hits[2, k]
                        L[_TMAX, k] = t
                        R[RTLIM, k] = _up32(widen(t, L[_SLACK, k]))
                else:
                    L[_BT, k] = t
                    K[_BP, k] = p
                    done |= 1 << k
                    m &= ~(1 << k)
            if m == 0:
                break
        return done
    while m != 0:
        k = trailing_zeros(m)
        m &= m - 1
        kx = K[_KX, k]
        ky = K[_KY, k]
        kz = K[_KZ, k]
        okx = L[_OKX, k]
        oky = L[_OKY, k]
        okz = L[_OKZ, k]
        sx = L[_SX, k]
        sy = L[_SY, k]
        sz = L[_SZ, k]
        tmin = L[_TMIN, k]
        tmax = L[_TMAX, k]
        best_t = L[_BT, k]
        best_p = K[_BP, k]
        bu = L[_BU, k]
        bv = L[_BV, k]
        K[_TST, k] += cnt
        for j in range(idx, idx + cnt):
            t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
            if t < INF:
                p = prim_ids[j]
                if mode == CLOSEST:
                    best_t, best_p, bu, bv, tmax = take_closer(t, p, u, v, best_t, best_p, bu, bv, tmax)
                else:
                    best_t = t
                    best_p = p
                    done |= 1 << k
                    break
        if best_t != L[_BT, k] or best_p != K[_BP, k]:
            L[_BT, k] = best_t
            K[_BP, k] = best_p
            L[_BU, k] = bu
            L[_BV, k] = bv
            L[_TMAX, k] = tmax
            R[RTLIM, k] = _up32(widen(tmax, L[_SLACK, k]))
    return done


@inline_kernel
def _packet(rows, refs32, tris, prim_ids, mode, root_mask, min_lanes, stats, uni, R, L, K, hits,
            pk_i, pk_c, pk_m, pk_t, keys, masks, order, stack_i, stack_c, stack_t, tn, lanes):
    """Walk the tree with the rays of ``root_mask`` as one packet (subtrees reached by fewer than
    ``min_lanes`` of them: one ray at a time)."""
    live = root_mask
    lim = INF
    changed = True
    idx = 0
    cnt = 0
    m = root_mask
    sp = 0
    while True:
        m &= live
        if m != 0:
            if popcount(m) < min_lanes:
                q = m
                while q != 0:
                    k = trailing_zeros(q)
                    q &= q - 1
                    if _finish_lane(rows, refs32, tris, prim_ids, idx, cnt, mode, k, R, L, K,
                                    stack_i, stack_c, stack_t, tn, lanes):
                        live &= ~(1 << k)
                changed = True
            elif cnt > 0:
                live &= ~_leaf(tris, prim_ids, idx, cnt, mode, m, uni, R, L, K, hits)
                changed = True
            else:
                if stats:
                    q = m
                    while q != 0:
                        k = trailing_zeros(q)
                        q &= q - 1
                        K[_VIS, k] += W
                nh = 0
                for s in range(W):
                    ms, key = _box(R, rows, idx, s, W, m)
                    if ms != 0:
                        q = nh  # insertion by entry distance: order[0] nearest
                        while q > 0 and keys[order[q - 1]] > key:
                            order[q] = order[q - 1]
                            q -= 1
                        order[q] = s
                        keys[s] = key
                        masks[s] = ms
                        nh += 1
                if nh > 0:
                    r = np.uint64(idx)
                    ref0 = 6 * W
                    for q in range(nh - 1, 0, -1):
                        s = order[q]
                        pk_i[sp] = refs32[r, np.uint64(ref0 + 2 * s)]
                        pk_c[sp] = refs32[r, np.uint64(ref0 + 2 * s + 1)]
                        pk_m[sp] = masks[s]
                        pk_t[sp] = keys[s]
                        sp += 1
                    s = order[0]
                    idx = np.int64(refs32[r, np.uint64(ref0 + 2 * s)])
                    cnt = np.int64(refs32[r, np.uint64(ref0 + 2 * s + 1)])
                    m = masks[s]
                    continue
        if live == 0:
            break
        if changed and mode == CLOSEST:  # some far limits shrank
            lim = _max_limit(R, live)
            changed = False
        found = False
        while sp > 0:
            sp -= 1
            if mode != CLOSEST or pk_t[sp] <= lim:
                idx = pk_i[sp]
                cnt = pk_c[sp]
                m = pk_m[sp]
                found = True
                break
        if not found:
            break


@chunk_kernel
def _chunks(first, step, root, rows, refs32, tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v,
            counters, paths, min_lanes, cos_min, spread, simd_tri):
    """Rays of chunks ``first, first + step, ...`` (``RAY_CHUNK`` rays each) of :func:`query`, packet by
    packet. Returns how many chunks it did."""
    n = O.shape[0]
    empty = rows.shape[0] == 0
    scale = _traverse._scale(root)
    extent = 0.0
    if not empty:
        for a in range(3):
            e = np.float64(root[3 + a]) - np.float64(root[a])
            if e > extent:
                extent = e
    stats = counters.shape[0] > 0
    R = np.empty((PACKET_ROWS, P), np.float32)
    L = np.empty((_L_ROWS, P))
    K = np.empty((_K_ROWS, P), np.int64)
    hits = np.empty((3, P))
    pk_i = np.empty(STACK_SIZE, np.int64)
    pk_c = np.empty(STACK_SIZE, np.int64)
    pk_m = np.empty(STACK_SIZE, np.int64)
    pk_t = np.empty(STACK_SIZE, np.float32)
    keys = np.empty(W, np.float32)
    masks = np.empty(W, np.int64)
    order = np.empty(W, np.int64)
    stack_i = np.empty(STACK_SIZE, np.int64)
    stack_c = np.empty(STACK_SIZE, np.int64)
    stack_t = np.empty(STACK_SIZE, np.float32)
    tn = np.empty(W, np.float32)
    lanes = np.empty(W, np.int64)
    for a in range(PACKET_ROWS):  # lanes past the last ray stay inactive, with harmless values
        for k in range(P):
            R[a, k] = 0.0
    done = 0
    for c in range(first, (n + RAY_CHUNK - 1) // RAY_CHUNK, step):
        done += 1
        end = min(n, (c + 1) * RAY_CHUNK)
        for p0 in range(c * RAY_CHUNK, end, P):
            root_mask = 0
            took = 0
            for k in range(P):
                i = p0 + k
                if i < end:
                    fits, inside = _setup_lane(root, O, D, TMIN, TMAX, i, k, scale, empty, R, L, K)
                    if fits:
                        took |= 1 << k
                        if inside:
                            root_mask |= 1 << k
                    else:
                        paths[i] = SCALAR
            as_packet = (popcount(root_mask) >= min_lanes and _coherent(L, K, root_mask, cos_min)
                         and _origins_close(R, root_mask, extent, spread))
            uni = simd_tri != 0 and as_packet
            if uni:
                f = trailing_zeros(root_mask)
                q = root_mask
                while q != 0:
                    k = trailing_zeros(q)
                    q &= q - 1
                    if K[_KX, k] != K[_KX, f] or K[_KY, k] != K[_KY, f] or K[_KZ, k] != K[_KZ, f]:
                        uni = False
            if root_mask != 0:
                _packet(rows, refs32, tris, prim_ids, mode, root_mask, min_lanes if as_packet else P + 1, stats,
                        uni, R, L, K, hits, pk_i, pk_c, pk_m, pk_t, keys, masks, order, stack_i, stack_c, stack_t, tn, lanes)
            q = took
            while q != 0:
                k = trailing_zeros(q)
                q &= q - 1
                i = p0 + k
                paths[i] = PACKET if as_packet else ONE_RAY
                record(mode, i, L[_BT, k], K[_BP, k], L[_BU, k], L[_BV, k], 0, out_t, out_prim, out_u, out_v)
                count_work(counters, i, K[_VIS, k], K[_TST, k], 0)
    return done




def query_rays(root, rows, refs32, tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v,
               counters, paths, min_lanes, cos_min, spread, simd_tri, threads=None):
    """``CLOSEST`` or ``ANY`` for every ray: :func:`_chunks` in ``threads`` Python threads (``None``:
    Numba's thread count), thread ``k`` taking chunks ``k, k + threads, ...`` (interleaved, so that
    expensive image regions are shared). Writes each ray's path to ``paths`` (:data:`ONE_RAY`,
    :data:`PACKET`, or :data:`SCALAR` for the rays the float32 walks do not take, which
    the caller gives the scalar walk). ``min_lanes, cos_min, spread, simd_tri``: the coherence policy
    (:data:`POLICIES`), run-time values (one compiled kernel for every policy)."""
    n = len(O)
    chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    workers = max(1, min(numba.get_num_threads() if threads is None else int(threads), chunks))
    args = (root, rows, refs32, tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, counters,
            paths, min_lanes, cos_min, spread, simd_tri)
    if workers == 1:
        _chunks(0, 1, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        list(pool.map(lambda k: _chunks(k, workers, *args), range(workers)))


def query(root, nodes, refs, rows, tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, offsets,
          counters, which="auto", spheres=None):
    """The :mod:`spacetrees._kernels.queries` entry point with the float32 ``rows``
    (:func:`._traverse_simd.simd_rows`) added: ``CLOSEST``/``ANY`` by :func:`query_rays` under coherence
    policy ``which`` (rays it does not take, and ``COUNT``/``FILL``, by :func:`._traverse.query`), in
    Numba's current thread count; ``spheres``: whether ``tris`` has sphere rows (``None``: look). Returns
    ``{"packet": rays, "one_ray": rays, "scalar": rays}`` (``None`` for ``COUNT``/``FILL``)."""
    if mode not in (CLOSEST, ANY):
        _traverse.query(root, nodes, refs, tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v,
                        offsets, counters)
        return None
    n = len(O)
    paths = np.zeros(n, np.uint8)
    min_lanes, cos_min, spread, simd_tri = policy(which)
    if simd_tri and (has_spheres(tris) if spheres is None else spheres):  # sphere rows: the one-ray-at-a-time leaf test (tri_hit's sphere branch)
        simd_tri = 0
    query_rays(root, rows, rows.view(np.int32), tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u,
               out_v, counters, paths, min_lanes, cos_min, spread, simd_tri)
    rest = np.flatnonzero(paths == SCALAR)
    if len(rest):
        sub = [a[rest] if len(a) else a for a in (out_t, out_prim, out_u, out_v)]
        c = counters[rest] if len(counters) else counters
        _traverse.query(root, nodes, refs, tris, prim_ids, O[rest], D[rest], TMIN[rest], TMAX[rest], mode, *sub,
                        offsets, c)
        for a, s in zip((out_t, out_prim, out_u, out_v), sub):
            if len(a):
                a[rest] = s
        if len(counters):
            counters[rest] = c
    counts = np.bincount(paths, minlength=3)
    return {"packet": int(counts[PACKET]), "one_ray": int(counts[ONE_RAY]), "scalar": int(counts[SCALAR])}
