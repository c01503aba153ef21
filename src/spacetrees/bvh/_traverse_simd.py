"""One-ray BVH4 traversal with the explicit-SIMD float32 node test (part of ``kernel="simd"``).

The walk is :mod:`._traverse`'s ordered stack walk with the ``W = 4`` child boxes of a row tested at
once by :func:`spacetrees._kernels.simd.box_test` (packed float32 slab test) and Embree-style child
ordering (Wald, Benthin, Woop et al., "Embree: A Kernel Framework for Efficient CPU Ray Tracing", ACM
TOG 33(4), 2014): one child hit is visited without a push; two are ordered by one compare; three or
four by an insertion sort of the hit lanes. Triangles are tested in float64 with the watertight test,
exactly as in the scalar walk, so hits are the same.

Conservative float32 boxes (Ize, "Robust BVH Ray Traversal", JCGT 2(2), 2013), so that the float32 box
test never culls a box holding a hit the float64 triangle test finds:

* rows of a float64 tree are copied to float32 with the bounds rounded *outward*
  (:func:`simd_rows`); a float32 tree's rows are exact already and used as they are;
* the far distance is widened by ``1 + 2 gamma(3)`` of float32 plus a margin
  (:data:`spacetrees._kernels.simd.SLAB_UP32`), the interval's end is rounded up to float32;
* a per-ray pad covers the rounding of the float64 origin to float32 (``4 max_k |o_k - fl(o_k)| |1/d_k|``)
  plus the ray's slack of the scalar walk (:func:`spacetrees._kernels.rays.ray_slack`);
* a ray whose origin or reciprocal direction does not fit float32 comfortably (``|o| > 1e18``,
  ``1e-18 > |1/d| > 1e18`` finite) is answered by the scalar float64 walk instead.

Only ``CLOSEST`` and ``ANY`` use this walk; ``COUNT`` and ``FILL`` go to :func:`._traverse.query`. Its
entry point is the packet kernel (:mod:`._traverse_packet`), which walks incoherent rays, and the last
few rays of a packet, one at a time with :func:`walk_from`.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel
from .._kernels.floats import INF, widen
from .._kernels.hits import take_closer
from .._kernels.queries import CLOSEST
from .._kernels.simd import SLAB_DOWN32, SLAB_UP32, box_test, compress, lowest_bit
from .._kernels.rays import ray_begin, ray_watertight
from .._kernels.triangles import tri_hit
from .._kernels.volumes import slab_axis
from . import _traverse

W = _traverse.WIDTH
STACK_SIZE = _traverse.STACK_SIZE
#: Largest origin coordinate and reciprocal-direction magnitude the float32 walk takes.
BIG = 1e18


def simd_rows(nodes):
    """Float32 rows for the SIMD walk: ``nodes`` itself when it is float32 (its boxes are exact),
    else a float32 copy with every lower bound rounded down and every upper bound rounded up, and the
    ``(index, count)`` references as int32 (read through ``rows.view(int32)``)."""
    if nodes.dtype == np.float32:
        return nodes
    rows = np.empty(nodes.shape, np.float32)
    box = nodes[:, : 6 * W]
    b32 = box.astype(np.float32)
    lo = b32[:, : 3 * W]
    hi = b32[:, 3 * W:]
    lo[:] = np.where(lo.astype(np.float64) > box[:, : 3 * W], np.nextafter(lo, np.float32(-np.inf)), lo)
    hi[:] = np.where(hi.astype(np.float64) < box[:, 3 * W:], np.nextafter(hi, np.float32(np.inf)), hi)
    rows[:, : 6 * W] = b32
    refs = nodes.view(np.int64)[:, 6 * W:]
    if len(refs) and refs.max() >= 2**31:
        raise ValueError("tree too large for the simd kernel (references beyond int32)")
    rows.view(np.int32)[:, 6 * W:] = refs
    return rows


@inline_kernel
def _up32(x):
    """``x`` rounded up to float32."""
    y = np.float32(x)
    if np.float64(y) < x:
        y = np.nextafter(y, np.float32(np.inf))
    return y


@inline_kernel
def _down32(x):
    y = np.float32(x)
    if np.float64(y) > x:
        y = np.nextafter(y, np.float32(-np.inf))
    return y


@inline_kernel
def _fits(o, inv):
    return abs(o) <= BIG and (abs(inv) == INF or (abs(inv) <= BIG and abs(inv) >= 1.0 / BIG))


@inline_kernel
def _origin_err(o, inv):
    """``|o - fl32(o)| |inv|`` (0 for an axis-parallel ray: rounding is monotone and the float32 box
    contains the float64 one, so the slab of such an axis keeps its answer)."""
    if abs(inv) == INF:
        return 0.0
    return abs(o - np.float64(np.float32(o))) * abs(inv)


@inline_kernel
def _limit(tl32, pad):
    """The padded far limit the box test uses, in float64: for comparing popped entry distances."""
    t = np.float64(tl32)
    if t >= 0.0:
        return t * SLAB_UP32 + np.float64(pad)
    return t * SLAB_DOWN32 + np.float64(pad)


@inline_kernel
def _ray_start(root, O, D, TMIN, TMAX, i, scale, empty):
    """:func:`._traverse._ray_start` with the root box read in place (no ``reshape`` per ray, which
    costs an array allocation in a serial kernel)."""
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
    nx = 0 if ix >= 0.0 else 3 * W
    ny = W if iy >= 0.0 else 4 * W
    nz = 2 * W if iz >= 0.0 else 5 * W
    ok = (tmin <= tmax) and not empty
    if ok:
        t0, t1 = slab_axis(np.float64(root[0]), np.float64(root[3]), ox, ix, tmin, widen(tmax, slack), slack)
        t0, t1 = slab_axis(np.float64(root[1]), np.float64(root[4]), oy, iy, t0, t1, slack)
        t0, t1 = slab_axis(np.float64(root[2]), np.float64(root[5]), oz, iz, t0, t1, slack)
        ok = t0 <= t1
    kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
    return (ok, tmin, tmax, ox, oy, oz, ix, iy, iz, nx, ny, nz, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz)


@inline_kernel
def ray_pad(ox, oy, oz, ix, iy, iz, slack):
    """The per-ray float32 pad of the far limit: the ray's slack plus 4x the rounding of its origin to
    float32 (in distance units), rounded up."""
    e = max(_origin_err(ox, ix), max(_origin_err(oy, iy), _origin_err(oz, iz)))
    return _up32((slack + 4.0 * e) * (1.0 + 1e-6))


@inline_kernel
def walk_from(rows, refs32, tris, prim_ids, idx, cnt, mode, ray, ray32, state, scratch):
    """The one-ray ordered walk of the subtree ``(idx, cnt)`` (a row, or a leaf when ``cnt > 0``; the
    whole tree is ``(0, 0)``) from the ray's current state. The packet walk (:mod:`._traverse_packet`)
    finishes its last few lanes with it. (Tuples keep the call under 30 arguments, beyond which Python
    3.11 compiles a call as ``f(*args)``, which Numba does not inline.)

    Parameters
    ----------
    ray : tuple
        ``(tmin, tmax, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz, nx, ny, nz)``: the interval (``tmax``
        already shrunk to the best hit so far), slack, watertight-test constants and near-plane columns.
    ray32 : tuple of float32
        ``(ox, oy, oz, ix, iy, iz, tmin, pad)``: origin, reciprocal direction, ``tmin`` rounded down, pad.
    state : tuple
        ``(best_t, best_p, bu, bv, visits, tests)`` so far.
    scratch : tuple of arrays
        ``(stack_i, stack_c, stack_t, tn, lanes)``.

    Returns
    -------
    best_t, best_p, bu, bv, tmax, visits, tests
        For ``ANY``, ``best_t < inf`` means a hit was found.
    """
    tmin, tmax, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz, nx, ny, nz = ray
    ox32, oy32, oz32, ix32, iy32, iz32, tmin32, pad = ray32
    best_t, best_p, bu, bv, visits, tests = state
    stack_i, stack_c, stack_t, tn, lanes = scratch
    tl32 = _up32(widen(tmax, slack))
    sp = 0
    ref0 = 6 * W
    while True:
        if cnt > 0:
            done = False
            for j in range(idx, idx + cnt):
                tests += 1
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                if t < INF:
                    p = prim_ids[j]
                    if mode == CLOSEST:
                        best_t, best_p, bu, bv, tmax = take_closer(t, p, u, v, best_t, best_p, bu, bv, tmax)
                        tl32 = _up32(widen(tmax, slack))
                    else:
                        best_t = t
                        best_p = p
                        done = True
                        break
            if done:
                break
        else:
            visits += W
            m = box_test(rows, idx, nx, ny, nz, ox32, oy32, oz32, ix32, iy32, iz32, tmin32, tl32, pad, tn)
            if m != 0:
                r = np.uint64(idx)
                if (m & (m - 1)) == 0:  # one child: no push
                    s = lowest_bit(m)
                    idx = np.int64(refs32[r, np.uint64(ref0 + 2 * s)])
                    cnt = np.int64(refs32[r, np.uint64(ref0 + 2 * s + 1)])
                    continue
                nh = compress(m, lanes)
                if nh == 2:  # two children: one compare
                    a = lanes[0]
                    b = lanes[1]
                    if tn[b] < tn[a]:
                        a, b = b, a
                    stack_i[sp] = refs32[r, np.uint64(ref0 + 2 * b)]
                    stack_c[sp] = refs32[r, np.uint64(ref0 + 2 * b + 1)]
                    stack_t[sp] = tn[b]
                    sp += 1
                    idx = np.int64(refs32[r, np.uint64(ref0 + 2 * a)])
                    cnt = np.int64(refs32[r, np.uint64(ref0 + 2 * a + 1)])
                    continue
                for q in range(1, nh):  # three or four: insertion sort of the lanes by entry distance
                    s = lanes[q]
                    k = q
                    while k > 0 and tn[lanes[k - 1]] > tn[s]:
                        lanes[k] = lanes[k - 1]
                        k -= 1
                    lanes[k] = s
                for q in range(nh - 1, 0, -1):
                    s = lanes[q]
                    stack_i[sp] = refs32[r, np.uint64(ref0 + 2 * s)]
                    stack_c[sp] = refs32[r, np.uint64(ref0 + 2 * s + 1)]
                    stack_t[sp] = tn[s]
                    sp += 1
                s = lanes[0]
                idx = np.int64(refs32[r, np.uint64(ref0 + 2 * s)])
                cnt = np.int64(refs32[r, np.uint64(ref0 + 2 * s + 1)])
                continue
        found, idx, cnt, sp = _traverse.pop_entry(stack_i, stack_c, stack_t, sp, mode, _limit(tl32, pad), idx, cnt)
        if not found:
            break
    return best_t, best_p, bu, bv, tmax, visits, tests
