"""The SIMD layer (:mod:`spacetrees._kernels.simd`): every intrinsic against its scalar twin and a NumPy
reference, on random lanes and on NaN, +-inf and +-0 lanes (Hypothesis)."""

from __future__ import annotations

import os
import subprocess
import sys

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

from spacetrees._kernels import simd as S

SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 1e-30, 3e38]
lane = hs.one_of(hs.sampled_from(SPECIAL), hs.floats(-1e6, 1e6, width=32))
lanes8 = hs.lists(lane, min_size=8, max_size=8).map(lambda v: np.array(v, np.float32))
finite = hs.floats(-1e3, 1e3, width=32)


@numba.njit
def _elementwise(a, b, o, inv, out):
    """Every array-level intrinsic and its scalar twin, W = 4 and 8, in one compiled function."""
    S.vmin(a, b, out[0], 8)
    S.vmin_scalar(a, b, out[1], 8)
    S.vmax(a, b, out[2], 8)
    S.vmax_scalar(a, b, out[3], 8)
    S.vsub_mul(a, o, inv, out[4], 8)
    S.vsub_mul_scalar(a, o, inv, out[5], 8)
    S.vmin(a, b, out[6], 4)
    masks = (S.cmp_le_mask(a, b, 8), S.cmp_le_mask_scalar(a, b, 8), S.cmp_le_mask(a, b, 4),
             S.cmp_le_mask_scalar(a, b, 4))
    mins = (S.hmin(a, 8), S.hmin_scalar(a, 8), S.hmin(a, 4), S.hmin_scalar(a, 4))
    return masks, mins


@numba.njit
def _compress(mask, lanes):
    n = S.compress(mask, lanes)
    low = S.lowest_bit(mask) if mask != 0 else -1
    return n, low


@numba.njit
def _boxes(rows, row, n, ray, out):
    """Both fused box tests (W = 4 and 8) and their scalar twins on one ray; ``out`` is (4, 8)."""
    m0 = S.box_test4(rows, row, n[0], n[1], n[2], ray[0], ray[1], ray[2], ray[3], ray[4], ray[5], ray[6], ray[7],
                     ray[8], out[0])
    m1 = S.box_test4_scalar(rows, row, n[0], n[1], n[2], ray[0], ray[1], ray[2], ray[3], ray[4], ray[5], ray[6],
                            ray[7], ray[8], out[1])
    S.prefetch(rows, row)
    return m0, m1


@numba.njit
def _boxes8(rows, row, n, ray, out):
    m0 = S.box_test8(rows, row, n[0], n[1], n[2], ray[0], ray[1], ray[2], ray[3], ray[4], ray[5], ray[6], ray[7],
                     ray[8], out[2])
    m1 = S.box_test8_scalar(rows, row, n[0], n[1], n[2], ray[0], ray[1], ray[2], ray[3], ray[4], ray[5], ray[6],
                            ray[7], ray[8], out[3])
    return m0, m1


def _same(x, y):
    """Equal lane values with NaN equal to NaN (+0 and -0 compare equal)."""
    np.testing.assert_array_equal(x, y)  # assert_array_equal treats NaN == NaN


@settings(max_examples=80, deadline=None)
@given(lanes8, lanes8, finite, hs.sampled_from(SPECIAL[1:] + [0.5, -2.0]))
def test_elementwise_match_scalar_and_numpy(a, b, o, inv):
    out = np.zeros((7, 8), np.float32)
    (m8, m8s, m4, m4s), (h8, h8s, h4, h4s) = _elementwise(a, b, np.float64(o), np.float64(inv), out)
    with np.errstate(invalid="ignore", over="ignore"):
        ref_min = np.where(a < b, a, b)  # NaN in a gives b: the slab test's rule
        ref_max = np.where(a > b, a, b)
        ref_sm = (a - np.float32(o)) * np.float32(inv)
        le = a <= b
    _same(out[0], ref_min)
    _same(out[1], ref_min)
    _same(out[2], ref_max)
    _same(out[3], ref_max)
    _same(out[4], ref_sm)
    _same(out[5], ref_sm)
    _same(out[6][:4], ref_min[:4])
    ref_mask = int(sum(1 << s for s in range(8) if le[s]))
    assert m8 == m8s == ref_mask
    assert m4 == m4s == ref_mask & 15
    finite_a = np.where(np.isnan(a), np.inf, a)
    assert h8 == h8s == finite_a.min()
    assert h4 == h4s == finite_a[:4].min()


def test_nan_never_wins_min_max():
    """``0 * inf`` gives NaN: it must leave the other operand (a ray in a slab plane keeps its interval)."""
    a = np.full(8, np.nan, np.float32)
    b = np.arange(8, dtype=np.float32)
    out = np.zeros((7, 8), np.float32)
    _elementwise(a, b, 0.0, 1.0, out)
    _same(out[0], b)
    _same(out[2], b)


@settings(max_examples=100, deadline=None)
@given(hs.integers(0, 255))
def test_compress(mask):
    lanes = np.full(8, -1, np.int64)
    n, low = _compress(mask, lanes)
    bits = [s for s in range(8) if mask >> s & 1]
    assert n == len(bits)
    assert lanes[:n].tolist() == bits
    assert low == (bits[0] if bits else -1)


def _rows(rng, W, specials):
    """Two random rows of a W-wide node (SoA planes), some slots inverted (empty) or flat."""
    lo = rng.uniform(-2, 2, (2, 3, W)).astype(np.float32)
    ext = rng.uniform(0, 2, (2, 3, W)).astype(np.float32)
    if specials:
        ext[rng.random((2, 3, W)) < 0.2] = 0.0  # flat boxes
    hi = lo + ext
    rows = np.zeros((2, 8 * W), np.float32)
    rows[:, : 3 * W] = lo.reshape(2, -1)
    rows[:, 3 * W: 6 * W] = hi.reshape(2, -1)
    empty = rng.random((2, W)) < 0.2
    for r, s in zip(*np.nonzero(empty)):
        rows[r, [k * W + s for k in range(3)]] = np.inf
        rows[r, [k * W + s for k in range(3, 6)]] = -np.inf
    return rows


def _ray(rng, specials, rows, W):
    o = rng.uniform(-3, 3, 3).astype(np.float32)
    d = rng.normal(size=3)
    if specials:
        for k in range(3):
            if rng.random() < 0.3:
                d[k] = rng.choice([0.0, -0.0])
            if rng.random() < 0.2:  # origin exactly on a box plane
                o[k] = rows[0, k * W + int(rng.integers(W))]
        if not np.any(d):
            d[0] = 1.0
    with np.errstate(divide="ignore"):
        inv = 1.0 / d
    return o.astype(np.float64), d, inv


def _slab64(rows, row, W, o, inv, tmin, tmax):
    """Exact-ish float64 reference: which slots does the plain slab test hit?"""
    hit = 0
    with np.errstate(invalid="ignore"):
        for s in range(W):
            t0, t1 = tmin, tmax
            for k in range(3):
                lo = np.float64(rows[row, k * W + s])
                hi = np.float64(rows[row, (k + 3) * W + s])
                a, b = (lo - o[k]) * inv[k], (hi - o[k]) * inv[k]
                if inv[k] < 0:
                    a, b = b, a
                t0 = a if a > t0 else t0
                t1 = b if b < t1 else t1
            if t0 <= t1:
                hit |= 1 << s
    return hit


@pytest.mark.parametrize("specials", [False, True])
def test_box_test_matches_scalar_and_is_conservative(specials):
    rng = np.random.default_rng(3 if specials else 4)
    for trial in range(400):
        for W, fn in ((4, _boxes), (8, _boxes8)):
            rows = _rows(rng, W, specials)
            o, d, inv = _ray(rng, specials, rows, W)
            n = np.array([0 if inv[0] >= 0 else 3 * W, W if inv[1] >= 0 else 4 * W,
                          2 * W if inv[2] >= 0 else 5 * W], np.int64)
            tmax = float(rng.choice([np.inf, rng.uniform(0, 4)]))
            ray = np.array([o[0], o[1], o[2], inv[0], inv[1], inv[2], 0.0, tmax, 0.0])
            out = np.zeros((4, 8), np.float32)
            m_vec, m_sca = fn(rows, 0, n, ray, out)
            assert m_vec == m_sca, (trial, W)
            k = 0 if W == 4 else 2
            _same(out[k][:W], out[k + 1][:W])
            # the float32 test never culls what the float64 slab test hits (origin is float32 here)
            ref = _slab64(rows, 0, W, o, inv, 0.0, tmax)
            assert ref & ~m_vec == 0, (trial, W, ref, m_vec)


@pytest.mark.slow  # a fresh interpreter compiling without the cache (~6-15 s)
def test_generic_cpu_compiles():
    """The IR is generic: it compiles and agrees under ``NUMBA_CPU_NAME=generic`` (no named x86 intrinsics)."""
    code = (
        "import numpy as np, numba\n"
        "from spacetrees._kernels import simd as S\n"
        "@numba.njit\n"
        "def f(a, b, o):\n"
        "    S.vmin(a, b, o, 8)\n"
        "    return S.cmp_le_mask(a, b, 8), S.hmin(a, 8)\n"
        "a = np.array([np.nan, 1, -0.0, 3, np.inf, -np.inf, 2, 5], np.float32)\n"
        "b = np.arange(8, dtype=np.float32)\n"
        "o = np.zeros(8, np.float32)\n"
        "m, h = f(a, b, o)\n"
        "assert m == sum(1 << s for s in range(8) if a[s] <= b[s]) and h == -np.inf\n"
        "assert np.array_equal(o, np.where(a < b, a, b))\n"
        "print('ok')\n"
    )
    env = dict(os.environ, NUMBA_CPU_NAME="generic", NUMBA_CPU_FEATURES="", SPACETREES_NUMBA_CACHE="0",
               NUMBA_DISABLE_JIT="0")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]


@numba.njit
def _packet_boxes(R, rows, row, slot, mask, n, out, entry):
    """The packet node test (8 lanes), its scalar twin, and the one-ray fused test of each lane (its
    entry distance into ``entry``)."""
    m0, k0 = S.packet_box8(R, rows, row, slot, 4, mask)
    m1, k1 = S.packet_box8_scalar(R, rows, row, slot, 4, mask)
    one = 0
    for s in range(8):
        if S.box_test4_scalar(rows, row, n[s, 0], n[s, 1], n[s, 2], R[0, s], R[1, s], R[2, s], R[3, s], R[4, s],
                              R[5, s], R[6, s], R[7, s], R[8, s], out) >> slot & 1:
            one |= 1 << s
        entry[s] = out[slot]
    return m0, k0, m1, k1, one, S.popcount(mask), S.popcount_scalar(mask)


@pytest.mark.parametrize("specials", [False, True])
def test_packet_box_matches_one_ray_test(specials):
    """Each lane of the packet test is the one-ray test of that ray (same mask bit; the key is the
    smallest entry distance of the hit lanes), on rays with +-0/+-inf reciprocal components, origins on box
    planes, flat and empty boxes, and masked-off lanes."""
    rng = np.random.default_rng(11 if specials else 12)
    W = 4
    for trial in range(300):
        rows = _rows(rng, W, specials)
        R = np.zeros((S.PACKET_ROWS, 8), np.float32)
        n = np.zeros((8, 3), np.int64)
        for s in range(8):
            o, d, inv = _ray(rng, specials, rows, W)
            R[0:3, s] = o
            R[3:6, s] = inv
            R[7, s] = rng.choice([np.inf, rng.uniform(0, 4), -0.5])
            R[8, s] = rng.choice([0.0, 1e-3])
            n[s] = [0 if R[3, s] >= 0 else 3 * W, W if R[4, s] >= 0 else 4 * W, 2 * W if R[5, s] >= 0 else 5 * W]
        mask = int(rng.integers(0, 256)) if specials else 255
        slot = int(rng.integers(W))
        out = np.zeros(8, np.float32)
        entry = np.zeros(8, np.float32)
        m0, k0, m1, k1, one, c0, c1 = _packet_boxes(R, rows, 0, slot, mask, n, out, entry)
        assert m0 == m1 == one & mask, (trial, m0, m1, one, mask)
        assert c0 == c1 == bin(mask).count("1")
        hit = [s for s in range(8) if m0 >> s & 1]
        assert k0 == k1 == (entry[hit].min() if hit else np.inf), (trial, k0, k1, entry, hit)


@numba.njit
def _packet_tris(L, tris, j, kx, ky, kz, mask, out):
    out2 = np.empty_like(out)
    m0 = S.packet_tri8(L, tris, j, kx, ky, kz, mask, out)
    m1 = S.packet_tri8_scalar(L, tris, j, kx, ky, kz, mask, out2)
    return m0, m1, out2


@pytest.mark.parametrize("dtype", [np.float32, pytest.param(np.float64, marks=pytest.mark.slow)])
def test_packet_tri_matches_tri_hit(dtype):
    """The SIMD-over-rays watertight test gives :func:`tri_hit`'s mask and ``t, u, v`` bit for bit, on rays
    aimed at the triangle's vertices and edge midpoints (zero edge functions), through its plane (a flat
    triangle seen edge-on), with +-0 direction components, limits cutting the hit, and masked-off lanes."""
    from spacetrees._kernels.rays import ray_setup

    rng = np.random.default_rng(5)
    for trial in range(200):
        tri = rng.uniform(-1, 1, (3, 3))
        if trial % 5 == 0:
            tri[:, 2] = 0.0  # in the plane z = 0
        tris = tri.reshape(1, 9).astype(dtype)
        v = tris.reshape(3, 3).astype(np.float64)
        d0 = rng.normal(size=3)
        if trial % 7 == 0:
            d0[rng.integers(3)] = rng.choice([0.0, -0.0])
        kx, ky, kz, *_ = ray_setup(*d0)
        L = np.zeros((9, 8))
        for s in range(8):
            target = [v[0], v[1], v[2], (v[0] + v[1]) / 2, (v[1] + v[2]) / 2, v.mean(0), v[0] + 2 * (v[1] - v[0]),
                      rng.uniform(-1, 1, 3)][s]
            d = d0 + rng.normal(size=3) * 0.01  # same dominant axis and sign as d0 (kept when not)
            if ray_setup(*d)[:3] != (kx, ky, kz):
                d = d0.copy()
            o = target - 2.0 * d
            _, _, _, sx, sy, sz = ray_setup(*d)
            k = (kx, ky, kz)
            L[S.LOKX:S.LOKZ + 1, s] = o[list(k)]
            L[S.LSX, s], L[S.LSY, s], L[S.LSZ, s] = sx, sy, sz
            L[S.LTMIN, s] = 0.0
            L[S.LTMAX, s] = rng.choice([np.inf, 1.0, 3.0])
        mask = int(rng.integers(0, 256))
        out = np.zeros((3, 8))
        m0, m1, ref = _packet_tris(L, tris, 0, kx, ky, kz, mask, out)
        assert m0 == m1, (trial, m0, m1)
        for s in range(8):
            if m0 >> s & 1:
                np.testing.assert_array_equal(out[:, s], ref[:, s])
