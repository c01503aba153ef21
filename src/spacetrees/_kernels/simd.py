"""Explicit SIMD for the kernels: ``numba.extending.intrinsic`` with generic llvmlite vector IR.

Numba does not vectorise the 4- or 8-slot loops of a wide BVH node (LLVM unrolls them first and they
stay scalar), so the node test is written here as LLVM vector IR (``<W x float>``): packed loads,
``fsub``/``fmul``, minimum and maximum as ``fcmp`` + ``select``, a compare turned into a bitmask integer
(``bitcast <W x i1> to iW``). The IR is generic (no named x86 intrinsics), so it compiles on any target
(``NUMBA_CPU_NAME=generic`` gives SSE2 code, a modern x86 gives ``ymm``/``zmm`` code, ARM gives NEON) and
it is cached with ``cache=True`` like any kernel.

Rules kept from the scalar slab test (Ize, "Robust BVH Ray Traversal", JCGT 2(2), 2013):

* minimum and maximum are ``a < b ? a : b`` / ``a > b ? a : b`` with *ordered* compares, so a NaN from
  ``0 * inf`` (a ray lying in a slab plane) in ``a`` leaves ``b`` unchanged: ``llvm.minnum`` or
  ``fastmath`` (``nnan``) would turn such a NaN into a hit or a miss;
* no ``fastmath`` anywhere (``contract`` would fuse products into FMAs and break exact sign rules).

Every intrinsic has a scalar twin (``*_scalar``, plain ``@njit`` code with the same signature and
results); :data:`USE_SIMD` (environment ``SPACETREES_SIMD=0`` turns it off) picks which the traversal
kernels compile. The intrinsics do no bounds checks: callers pass rows that exist and output arrays of at
least ``W`` lanes.

Arrays used here: ``rows`` is a C-contiguous ``(r, c)`` float32 array; ``load`` reads ``W`` consecutive
floats of row ``row`` from column ``col``. The array-level helpers (:func:`vmin`, :func:`vmax`,
:func:`vsub_mul`, :func:`cmp_le_mask`, :func:`hmin`, :func:`compress`) exist so that each piece of IR is
tested against its scalar reference; the traversal uses the fused :func:`box_test`.
"""

from __future__ import annotations

import os

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.cpython.unsafe.numbers import trailing_zeros
from numba.extending import intrinsic

from .._config import inline_kernel

#: Whether the traversal kernels use the vector intrinsics (else their scalar twins).
USE_SIMD = os.environ.get("SPACETREES_SIMD", "1") != "0"

#: Unit roundoff of float32 and ``gamma(3)`` in float32 (Higham 2002).
EPS32 = 2.0**-24
GAMMA3_32 = 3 * EPS32 / (1 - 3 * EPS32)
#: Far-distance widening of the float32 box test: ``1 + 2 gamma(3)`` (Ize 2013) plus 4 ulps for the
#: rounding of the widening itself; negative far distances are scaled by :data:`SLAB_DOWN32`.
SLAB_UP32 = float(np.float32(1.0 + 2.0 * GAMMA3_32 + 4 * EPS32))
SLAB_DOWN32 = float(np.float32(1.0 - 2.0 * GAMMA3_32 - 4 * EPS32))

_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_F32 = ir.FloatType()


# ---------------------------------------------------------------------------- IR builders
def ir_splat(b, x, w):
    """``<w x T>`` with every lane ``x``."""
    vty = ir.VectorType(x.type, w)
    v = b.insert_element(ir.Constant(vty, ir.Undefined), x, ir.Constant(_I32, 0))
    return b.shuffle_vector(v, ir.Constant(vty, ir.Undefined), ir.Constant(ir.VectorType(_I32, w), [0] * w))


def ir_row_ptr(ctx, b, aryty, ary, row):
    """Pointer to the first element of row ``row`` of a C-contiguous 2-D array."""
    A = ctx.make_array(aryty)(ctx, b, ary)
    return b.gep(A.data, [b.mul(row, b.extract_value(A.shape, 1))])


def ir_load(b, base, col, w):
    """Unaligned load of ``w`` float32 lanes from ``base + col``."""
    vty = ir.VectorType(_F32, w)
    return b.load(b.bitcast(b.gep(base, [col]), vty.as_pointer()), align=4)


def ir_store(b, ptr, v):
    b.store(v, b.bitcast(ptr, v.type.as_pointer()), align=4)


def ir_min(b, x, y):
    """``x < y ? x : y`` lane-wise: a NaN in ``x`` gives ``y``."""
    return b.select(b.fcmp_ordered("<", x, y), x, y)


def ir_max(b, x, y):
    """``x > y ? x : y`` lane-wise: a NaN in ``x`` gives ``y``."""
    return b.select(b.fcmp_ordered(">", x, y), x, y)


def ir_mask(b, cond, w):
    """``<w x i1>`` compare result as an int64 bitmask (lane ``s`` -> bit ``s``)."""
    return b.zext(b.bitcast(cond, ir.IntType(w)), _I64)


def ir_hmin(b, v, w):
    """Horizontal minimum by halving shuffles; NaN lanes count as ``+inf`` (all NaN gives ``inf``)."""
    inf = ir_splat(b, ir.Constant(v.type.element, float("inf")), w)
    v = b.select(b.fcmp_ordered("==", v, v), v, inf)
    while w > 1:
        h = w // 2
        lo = b.shuffle_vector(v, v, ir.Constant(ir.VectorType(_I32, h), list(range(h))))
        hi = b.shuffle_vector(v, v, ir.Constant(ir.VectorType(_I32, h), list(range(h, w))))
        v = ir_min(b, lo, hi)
        w = h
    return b.extract_element(v, ir.Constant(_I32, 0))


def _f32(ctx, b, v, ty):
    return ctx.cast(b, v, ty, types.float32)


def _i64(ctx, b, v, ty):
    return ctx.cast(b, v, ty, types.int64)


# ---------------------------------------------------------------------------- array-level intrinsics
def _binary(op):
    @intrinsic
    def vop(typingctx, a, b_, out, w):
        if not isinstance(w, types.IntegerLiteral):
            return None
        W = w.literal_value
        sig = types.void(a, b_, out, w)

        def codegen(ctx, b, sig, args):
            pa = cgutils.create_struct_proxy(sig.args[0])(ctx, b, args[0]).data
            pb = cgutils.create_struct_proxy(sig.args[1])(ctx, b, args[1]).data
            po = cgutils.create_struct_proxy(sig.args[2])(ctx, b, args[2]).data
            zero = ir.Constant(_I64, 0)
            ir_store(b, po, op(b, ir_load(b, pa, zero, W), ir_load(b, pb, zero, W)))
            return ctx.get_dummy_value()

        return sig, codegen

    return vop


#: ``vmin(a, b, out, W)``: ``out[:W] = a < b ? a : b`` (float32 arrays, ``W`` a literal int).
vmin = _binary(ir_min)
#: ``vmax(a, b, out, W)``: ``out[:W] = a > b ? a : b``.
vmax = _binary(ir_max)


@intrinsic
def vsub_mul(typingctx, a, o, inv, out, w):
    """``out[:W] = (a[:W] - splat(o)) * splat(inv)`` in float32."""
    if not isinstance(w, types.IntegerLiteral):
        return None
    W = w.literal_value
    sig = types.void(a, o, inv, out, w)

    def codegen(ctx, b, sig, args):
        pa = cgutils.create_struct_proxy(sig.args[0])(ctx, b, args[0]).data
        po = cgutils.create_struct_proxy(sig.args[3])(ctx, b, args[3]).data
        O = ir_splat(b, _f32(ctx, b, args[1], sig.args[1]), W)
        inv_ = ir_splat(b, _f32(ctx, b, args[2], sig.args[2]), W)
        ir_store(b, po, b.fmul(b.fsub(ir_load(b, pa, ir.Constant(_I64, 0), W), O), inv_))
        return ctx.get_dummy_value()

    return sig, codegen


@intrinsic
def cmp_le_mask(typingctx, a, b_, w):
    """Bitmask of the lanes with ``a[s] <= b[s]`` (ordered: NaN lanes are 0), as int64."""
    if not isinstance(w, types.IntegerLiteral):
        return None
    W = w.literal_value
    sig = types.int64(a, b_, w)

    def codegen(ctx, b, sig, args):
        pa = cgutils.create_struct_proxy(sig.args[0])(ctx, b, args[0]).data
        pb = cgutils.create_struct_proxy(sig.args[1])(ctx, b, args[1]).data
        zero = ir.Constant(_I64, 0)
        return ir_mask(b, b.fcmp_ordered("<=", ir_load(b, pa, zero, W), ir_load(b, pb, zero, W)), W)

    return sig, codegen


@intrinsic
def hmin(typingctx, a, w):
    """Smallest of ``a[:W]`` (float32); NaN lanes are ignored (all NaN: ``inf``)."""
    if not isinstance(w, types.IntegerLiteral):
        return None
    W = w.literal_value
    sig = types.float32(a, w)

    def codegen(ctx, b, sig, args):
        pa = cgutils.create_struct_proxy(sig.args[0])(ctx, b, args[0]).data
        return ir_hmin(b, ir_load(b, pa, ir.Constant(_I64, 0), W), W)

    return sig, codegen


@intrinsic
def prefetch(typingctx, arr, row):
    """Hint the cache to load row ``row`` of a C-contiguous 2-D array (``llvm.prefetch``, read, high
    locality); a no-op on targets without prefetch."""
    sig = types.void(arr, row)

    def codegen(ctx, b, sig, args):
        p = ir_row_ptr(ctx, b, sig.args[0], args[0], _i64(ctx, b, args[1], sig.args[1]))
        i8p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(b.module, ir.FunctionType(ir.VoidType(), [i8p, _I32, _I32, _I32]),
                                            "llvm.prefetch.p0")
        b.call(fn, [b.bitcast(p, i8p), _I32(0), _I32(3), _I32(1)])
        return ctx.get_dummy_value()

    return sig, codegen


@inline_kernel
def vmin_scalar(a, b, out, w):
    """Scalar twin of :func:`vmin`."""
    for s in range(w):
        out[s] = a[s] if a[s] < b[s] else b[s]


@inline_kernel
def vmax_scalar(a, b, out, w):
    """Scalar twin of :func:`vmax`."""
    for s in range(w):
        out[s] = a[s] if a[s] > b[s] else b[s]


@inline_kernel
def vsub_mul_scalar(a, o, inv, out, w):
    """Scalar twin of :func:`vsub_mul`."""
    o32 = np.float32(o)
    i32 = np.float32(inv)
    for s in range(w):
        out[s] = (a[s] - o32) * i32


@inline_kernel
def cmp_le_mask_scalar(a, b, w):
    """Scalar twin of :func:`cmp_le_mask`."""
    m = 0
    for s in range(w):
        if a[s] <= b[s]:
            m |= 1 << s
    return m


@inline_kernel
def hmin_scalar(a, w):
    """Scalar twin of :func:`hmin`."""
    m = np.float32(np.inf)
    for s in range(w):
        if a[s] < m:
            m = a[s]
    return m


@inline_kernel
def compress(mask, lanes):
    """Write the indices of the set bits of ``mask`` to ``lanes`` (lowest first); return how many.

    Count-trailing-zeros and clear-lowest-bit per lane (``tzcnt``/``blsr`` on x86): for a mask of at
    most 8 bits that is what a vector compress costs anyway."""
    n = 0
    m = np.uint64(mask)
    while m != np.uint64(0):
        lanes[n] = np.int64(trailing_zeros(m))
        n += 1
        m &= m - np.uint64(1)
    return n


@inline_kernel
def lowest_bit(mask):
    """Index of the lowest set bit of a nonzero ``mask`` (``cttz``)."""
    return np.int64(trailing_zeros(np.uint64(mask)))


# ---------------------------------------------------------------------------- fused node test
def _make_box_test(W):
    @intrinsic
    def box_test(typingctx, rows, row, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, tlim, pad, out):
        sig = types.int64(rows, row, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, tlim, pad, out)

        def codegen(ctx, b, sig, args):
            a = sig.args
            base = ir_row_ptr(ctx, b, a[0], args[0], _i64(ctx, b, args[1], a[1]))
            po = cgutils.create_struct_proxy(a[14])(ctx, b, args[14]).data
            sp = lambda k: ir_splat(b, _f32(ctx, b, args[k], a[k]), W)  # noqa: E731
            t0 = sp(11)
            t1 = sp(12)
            for k in range(3):
                near = _i64(ctx, b, args[2 + k], a[2 + k])
                far = b.sub(ir.Constant(_I64, (2 * k + 3) * W), near)  # near at kW <-> far at (k+3)W
                o = sp(5 + k)
                inv = sp(8 + k)
                tn = b.fmul(b.fsub(ir_load(b, base, near, W), o), inv)
                tf = b.fmul(b.fsub(ir_load(b, base, far, W), o), inv)
                t0 = ir_max(b, tn, t0)
                t1 = ir_min(b, tf, t1)
            up = b.fmul(t1, ir_splat(b, ir.Constant(_F32, SLAB_UP32), W))
            down = b.fmul(t1, ir_splat(b, ir.Constant(_F32, SLAB_DOWN32), W))
            t1 = b.fadd(ir_max(b, up, down), sp(13))
            ir_store(b, po, t0)
            return ir_mask(b, b.fcmp_ordered("<=", t0, t1), W)

        return sig, codegen

    return box_test


box_test4 = _make_box_test(4)
box_test8 = _make_box_test(8)


def _make_box_test_scalar(W):
    @inline_kernel
    def box_test_scalar(rows, row, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, tlim, pad, out):
        """Scalar twin of :func:`box_test4` / :func:`box_test8` (same float32 arithmetic, same results)."""
        m = 0
        o3 = (np.float32(ox), np.float32(oy), np.float32(oz))
        i3 = (np.float32(ix), np.float32(iy), np.float32(iz))
        n3 = (nx, ny, nz)
        for s in range(W):
            t0 = np.float32(tmin)
            t1 = np.float32(tlim)
            for k in range(3):
                near = n3[k] + s
                far = (2 * k + 3) * W - n3[k] + s
                tn = (rows[row, near] - o3[k]) * i3[k]
                tf = (rows[row, far] - o3[k]) * i3[k]
                t0 = tn if tn > t0 else t0
                t1 = tf if tf < t1 else t1
            up = t1 * np.float32(SLAB_UP32)
            down = t1 * np.float32(SLAB_DOWN32)
            t1 = (up if up > down else down) + np.float32(pad)
            out[s] = t0
            if t0 <= t1:
                m |= 1 << s
        return m

    return box_test_scalar


box_test4_scalar = _make_box_test_scalar(4)
box_test8_scalar = _make_box_test_scalar(8)
#: The node test the traversal compiles (vector or scalar per :data:`USE_SIMD`).
box_test = box_test4 if USE_SIMD else box_test4_scalar


# ---------------------------------------------------------------------------- packet node test (SIMD over rays)
#: Rows of the float32 packet state ``R`` (``(PACKET_ROWS, P)``, one column per ray) that
#: :func:`packet_box8` reads: origin, reciprocal direction, ``tmin``, far limit, pad.
RX, RY, RZ, RIX, RIY, RIZ, RTMIN, RTLIM, RPAD = range(9)
PACKET_ROWS = 9


def _make_packet_box(P):
    @intrinsic
    def packet_box(typingctx, R, rows, row, slot, width, mask):
        sig = types.Tuple((types.int64, types.float32))(R, rows, row, slot, width, mask)

        def codegen(ctx, b, sig, args):
            a = sig.args
            vty = ir.VectorType(_F32, P)
            pr = ctx.make_array(a[0])(ctx, b, args[0]).data
            rv = lambda k: ir_load(b, pr, ir.Constant(_I64, k * P), P)  # noqa: E731
            base = ir_row_ptr(ctx, b, a[1], args[1], _i64(ctx, b, args[2], a[2]))
            slot_ = _i64(ctx, b, args[3], a[3])
            w = _i64(ctx, b, args[4], a[4])

            def plane(k):  # splat of rows[row, k * width + slot]
                return ir_splat(b, b.load(b.gep(base, [b.add(b.mul(ir.Constant(_I64, k), w), slot_)])), P)

            zero = ir.Constant(vty, [0.0] * P)
            t0 = rv(RTMIN)
            t1 = rv(RTLIM)
            for k in range(3):
                o = rv(RX + k)
                inv = rv(RIX + k)
                pos = b.fcmp_ordered(">=", inv, zero)  # the one-ray walk's near-plane rule (``ix >= 0``)
                lo = plane(k)
                hi = plane(k + 3)
                near = b.select(pos, lo, hi)
                far = b.select(pos, hi, lo)
                tn = b.fmul(b.fsub(near, o), inv)
                tf = b.fmul(b.fsub(far, o), inv)
                t0 = ir_max(b, tn, t0)
                t1 = ir_min(b, tf, t1)
            up = b.fmul(t1, ir_splat(b, ir.Constant(_F32, SLAB_UP32), P))
            down = b.fmul(t1, ir_splat(b, ir.Constant(_F32, SLAB_DOWN32), P))
            t1 = b.fadd(ir_max(b, up, down), rv(RPAD))
            hit = b.fcmp_ordered("<=", t0, t1)
            m = b.and_(ir_mask(b, hit, P), _i64(ctx, b, args[5], a[5]))
            bits = b.trunc(m, ir.IntType(P))
            lane_on = b.bitcast(bits, ir.VectorType(ir.IntType(1), P))
            key = ir_hmin(b, b.select(lane_on, t0, ir_splat(b, ir.Constant(_F32, float("inf")), P)), P)
            return ctx.make_tuple(b, sig.return_type, (m, key))

        return sig, codegen

    return packet_box


def _make_packet_box_scalar(P):
    @inline_kernel
    def packet_box_scalar(R, rows, row, slot, width, mask):
        """Scalar twin of :func:`packet_box8` / :func:`packet_box16` (same float32 arithmetic, same results)."""
        m = 0
        key = np.float32(np.inf)
        for s in range(P):
            t0 = R[RTMIN, s]
            t1 = R[RTLIM, s]
            for k in range(3):
                o = R[RX + k, s]
                inv = R[RIX + k, s]
                lo = rows[row, k * width + slot]
                hi = rows[row, (k + 3) * width + slot]
                near = lo if inv >= 0.0 else hi
                far = hi if inv >= 0.0 else lo
                tn = (near - o) * inv
                tf = (far - o) * inv
                t0 = tn if tn > t0 else t0
                t1 = tf if tf < t1 else t1
            up = t1 * np.float32(SLAB_UP32)
            down = t1 * np.float32(SLAB_DOWN32)
            t1 = (up if up > down else down) + R[RPAD, s]
            if t0 <= t1 and (mask >> s) & 1:
                m |= 1 << s
                if t0 < key:
                    key = t0
        return m, key

    return packet_box_scalar


packet_box8 = _make_packet_box(8)
packet_box16 = _make_packet_box(16)
packet_box8_scalar = _make_packet_box_scalar(8)
packet_box16_scalar = _make_packet_box_scalar(16)


@intrinsic
def popcount(typingctx, mask):
    """Number of set bits of an integer ``mask`` (``llvm.ctpop``: ``popcnt`` on x86), as int64."""
    sig = types.int64(mask)

    def codegen(ctx, b, sig, args):
        x = _i64(ctx, b, args[0], sig.args[0])
        fn = cgutils.get_or_insert_function(b.module, ir.FunctionType(_I64, [_I64]), "llvm.ctpop.i64")
        return b.call(fn, [x])

    return sig, codegen


@inline_kernel
def popcount_scalar(mask):
    """Scalar twin of :func:`popcount` (for a non-negative ``mask``)."""
    n = 0
    m = np.int64(mask)
    while m != 0:
        m &= m - 1
        n += 1
    return n


# ---------------------------------------------------------------------------- packet triangle test (SIMD over rays)
#: Rows of the float64 packet state ``L`` (``(LANE_ROWS, P)``) that :func:`packet_tri8` reads: the
#: interval, then the watertight-test origin and shear constants of each ray (:func:`tri_hit`'s arguments).
LTMIN, LTMAX, LSLACK, LOKX, LOKY, LOKZ, LSX, LSY, LSZ = range(9)


def _make_packet_tri(P):
    @intrinsic
    def packet_tri(typingctx, L, tris, j, kx, ky, kz, mask, out):
        """The watertight test (Woop, Benthin and Wald 2013) of triangle ``j`` against the rays of ``mask``
        sharing the axis permutation ``(kx, ky, kz)``: :func:`spacetrees._kernels.triangles.tri_hit`'s
        float64 arithmetic, operation for operation, on ``P`` lanes (so the same ``t, u, v``)."""
        sig = types.int64(L, tris, j, kx, ky, kz, mask, out)

        def codegen(ctx, b, sig, args):
            a = sig.args
            f64 = ir.DoubleType()
            vty = ir.VectorType(f64, P)
            pl = ctx.make_array(a[0])(ctx, b, args[0]).data
            po = ctx.make_array(a[7])(ctx, b, args[7]).data

            def rv(k):
                return b.load(b.bitcast(b.gep(pl, [ir.Constant(_I64, k * P)]), vty.as_pointer()), align=8)

            trow = ir_row_ptr(ctx, b, a[1], args[1], _i64(ctx, b, args[2], a[2]))
            ks = [_i64(ctx, b, args[3 + q], a[3 + q]) for q in range(3)]

            def tv(off, k):  # splat of float64(tris[j, off + k])
                x = b.load(b.gep(trow, [b.add(ir.Constant(_I64, off), k)]))
                if x.type != f64:
                    x = b.fpext(x, f64)
                return ir_splat(b, x, P)

            okx, oky, okz, sx, sy, sz, tmin, tmax = (rv(k) for k in (LOKX, LOKY, LOKZ, LSX, LSY, LSZ, LTMIN, LTMAX))
            kx, ky, kz = ks
            akx = b.fsub(tv(0, kx), okx)
            aky = b.fsub(tv(0, ky), oky)
            akz = b.fsub(tv(0, kz), okz)
            bkx = b.fsub(tv(3, kx), okx)
            bky = b.fsub(tv(3, ky), oky)
            bkz = b.fsub(tv(3, kz), okz)
            ckx = b.fsub(tv(6, kx), okx)
            cky = b.fsub(tv(6, ky), oky)
            ckz = b.fsub(tv(6, kz), okz)
            ax = b.fsub(akx, b.fmul(sx, akz))
            ay = b.fsub(aky, b.fmul(sy, akz))
            bx = b.fsub(bkx, b.fmul(sx, bkz))
            by = b.fsub(bky, b.fmul(sy, bkz))
            cx = b.fsub(ckx, b.fmul(sx, ckz))
            cy = b.fsub(cky, b.fmul(sy, ckz))
            e0 = b.fsub(b.fmul(cx, by), b.fmul(cy, bx))
            e1 = b.fsub(b.fmul(ax, cy), b.fmul(ay, cx))
            e2 = b.fsub(b.fmul(bx, ay), b.fmul(by, ax))
            z = ir.Constant(vty, [0.0] * P)
            neg = b.or_(b.or_(b.fcmp_ordered("<", e0, z), b.fcmp_ordered("<", e1, z)), b.fcmp_ordered("<", e2, z))
            pos = b.or_(b.or_(b.fcmp_ordered(">", e0, z), b.fcmp_ordered(">", e1, z)), b.fcmp_ordered(">", e2, z))
            det = b.fadd(b.fadd(e0, e1), e2)
            num = b.fadd(b.fadd(b.fmul(e0, b.fmul(sz, akz)), b.fmul(e1, b.fmul(sz, bkz))), b.fmul(e2, b.fmul(sz, ckz)))
            t = b.fdiv(num, det)
            ok = b.and_(b.not_(b.and_(neg, pos)), b.fcmp_unordered("!=", det, z))
            ok = b.and_(ok, b.and_(b.fcmp_ordered(">=", t, tmin), b.fcmp_ordered("<=", t, tmax)))
            b.store(t, b.bitcast(po, vty.as_pointer()), align=8)
            b.store(b.fdiv(e1, det), b.bitcast(b.gep(po, [ir.Constant(_I64, P)]), vty.as_pointer()), align=8)
            b.store(b.fdiv(e2, det), b.bitcast(b.gep(po, [ir.Constant(_I64, 2 * P)]), vty.as_pointer()), align=8)
            return b.and_(ir_mask(b, ok, P), _i64(ctx, b, args[6], a[6]))

        return sig, codegen

    return packet_tri


def _make_packet_tri_scalar(P):
    from .triangles import tri_hit

    @inline_kernel
    def packet_tri_scalar(L, tris, j, kx, ky, kz, mask, out):
        """Scalar twin of :func:`packet_tri8` (:func:`tri_hit` per lane; its sphere branch included)."""
        m = 0
        for s in range(P):
            if (mask >> s) & 1:
                t, u, v = tri_hit(tris, j, L[LOKX, s], L[LOKY, s], L[LOKZ, s], kx, ky, kz, L[LSX, s], L[LSY, s],
                                  L[LSZ, s], L[LTMIN, s], L[LTMAX, s])
                out[0, s] = t
                out[1, s] = u
                out[2, s] = v
                if t < np.inf:
                    m |= 1 << s
        return m

    return packet_tri_scalar


packet_tri8 = _make_packet_tri(8)
packet_tri8_scalar = _make_packet_tri_scalar(8)
