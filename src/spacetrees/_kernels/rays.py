"""Rays: validation and set-up of a batch at the public boundary (:func:`prepare_rays`), and the
per-ray prologue every traversal kernel starts with (:func:`ray_begin`, :func:`ray_watertight`).

:func:`ray_setup` computes the per-ray constants of the watertight ray/triangle test of Woop, Benthin
and Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1), 2013 (see :mod:`.triangles`);
:func:`ray_slack` the absolute rounding slack of a ray's distances.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, inline_kernel, kernel, parallel_kernel
from .floats import EPS


@inline_kernel
def ray_setup(dx, dy, dz):
    """Per-ray constants of the watertight test.

    Parameters
    ----------
    dx, dy, dz : float
        Ray direction (need not be normalised, must not be zero).

    Returns
    -------
    kx, ky, kz : int
        Axis permutation: ``kz`` is the dominant axis of the direction; ``kx`` and ``ky`` are swapped
        when ``d[kz] < 0`` to keep the winding.
    sx, sy, sz : float
        Shear constants.
    """
    ax = abs(dx)
    ay = abs(dy)
    az = abs(dz)
    if ax > ay:
        kz = 0 if ax > az else 2
    else:
        kz = 1 if ay > az else 2
    kx = kz + 1
    if kx == 3:
        kx = 0
    ky = kx + 1
    if ky == 3:
        ky = 0
    if kz == 0:
        dkz = dx
    elif kz == 1:
        dkz = dy
    else:
        dkz = dz
    if dkz < 0.0:
        kx, ky = ky, kx
    dkx = dx if kx == 0 else (dy if kx == 1 else dz)
    dky = dx if ky == 0 else (dy if ky == 1 else dz)
    return kx, ky, kz, dkx / dkz, dky / dkz, 1.0 / dkz


@inline_kernel
def ray_slack(ox, oy, oz, dx, dy, dz, scale):
    """Absolute rounding slack of a ray's distances, for comparing box distances with hit distances.

    A triangle's hit distance is computed from coordinates of magnitude ``|o| + scale`` (``scale`` =
    largest absolute coordinate of the structure's bounds), so it carries an absolute error of a few
    ulps of that magnitude divided by the dominant direction component, which is far more than a
    relative ulp of a small ``t``. Boxes (cells) are culled against ``t + slack`` so that a box
    holding a hit at the same computed distance as the best one is still visited.
    """
    m = max(abs(dx), max(abs(dy), abs(dz)))
    if not m > 0.0:
        return 0.0
    mag = max(abs(ox), max(abs(oy), abs(oz))) + scale
    return 16.0 * EPS * mag / m


@inline_kernel
def ray_begin(O, D, TMIN, TMAX, i, scale):
    """Per-ray set-up shared by every traversal kernel.

    Parameters
    ----------
    O, D : (n, 3) float64
        Ray origins and directions (already sanitised by the caller).
    TMIN, TMAX : (n,) float64
    i : int
        The ray.
    scale : float
        Largest absolute coordinate of the structure's bounds (see :func:`ray_slack`).

    Returns
    -------
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack
        The interval, origin, direction, reciprocal direction (``+-inf`` for zero components) and
        the ray's absolute rounding slack.
    """
    ox = O[i, 0]
    oy = O[i, 1]
    oz = O[i, 2]
    dx = D[i, 0]
    dy = D[i, 1]
    dz = D[i, 2]
    return (TMIN[i], TMAX[i], ox, oy, oz, dx, dy, dz, 1.0 / dx, 1.0 / dy, 1.0 / dz,
            ray_slack(ox, oy, oz, dx, dy, dz, scale))


@inline_kernel
def ray_chunk(n):
    """Rays per parallel task of a batch of ``n``: ``n / 256`` clipped to ``[RAY_CHUNK, 16 RAY_CHUNK]``.

    A task allocates its traversal scratch (stack, slot buffers) once. Numba splits the tasks of a
    ``prange`` statically into one contiguous share per thread, so tasks larger than ``RAY_CHUNK``
    cost no balance as long as there are a few per thread (256 tasks: 4 per thread on 64 threads),
    and save allocations (6 per 64 rays were ~5 ns of a ray that misses the root box). Not from
    ``numba.get_num_threads()``: a kernel that calls it cannot be cached.
    """
    return max(RAY_CHUNK, min(16 * RAY_CHUNK, n // 256))


@inline_kernel
def ray_watertight(ox, oy, oz, dx, dy, dz):
    """Constants of the watertight test for a ray: :func:`ray_setup`'s ``kx, ky, kz, sx, sy, sz`` and
    the origin permuted by them, ``okx, oky, okz`` (the arguments :func:`tri_hit` takes), picked from
    the values already in registers rather than reloaded from the ray arrays."""
    kx, ky, kz, sx, sy, sz = ray_setup(dx, dy, dz)
    okx = ox if kx == 0 else (oy if kx == 1 else oz)
    oky = ox if ky == 0 else (oy if ky == 1 else oz)
    okz = ox if kz == 0 else (oy if kz == 1 else oz)
    return kx, ky, kz, sx, sy, sz, okx, oky, okz


def prepare_rays(origins, directions, tmin, tmax):
    """Broadcast and validate a batch of rays.

    Parameters
    ----------
    origins, directions : (..., 3) float
        Broadcastable against each other.
    tmin, tmax : float or (...) float
        Broadcastable against the ray shape.

    Returns
    -------
    O, D : (n, 3) float64
        Contiguous rays: the caller's own arrays when they are already float64 with one row per ray
        and every ray is valid (kernels only read them), else fresh copies. Rays with a NaN/inf
        component or a zero direction are *invalid*: they are given ``tmin = inf, tmax = -inf`` (and a
        harmless origin and direction in the copies) so that every kernel reports a miss for them.
    TMIN, TMAX : (n,) float64
    shape : tuple
        The broadcast ray shape (``...``) for reshaping results.

    Notes
    -----
    Batches of more than ``_SERIAL_RAYS`` rays are checked, and copied where they must be (float32 rays,
    one origin for many directions, invalid rays), by one parallel pass (:func:`_copy_rays`) on the
    current Numba threads: for float32 rays that pass is the whole cost of the conversion.
    """
    o = _ray_array(origins, "origins")
    d = _ray_array(directions, "directions")
    try:
        shape = np.broadcast_shapes(o.shape, d.shape)
    except ValueError:
        raise ValueError(
            f"origins {o.shape} and directions {d.shape} do not broadcast to a common (..., 3) shape"
        ) from None
    shape = shape[:-1]
    n = int(np.prod(shape, dtype=np.int64))
    o2 = _rows(o, shape, n, (3,))
    d2 = _rows(d, shape, n, (3,))
    # intervals as float64 (one compiled signature per kernel): free for a scalar, a copy of a per-ray
    # float32 array
    lo = _float64(_rows(_interval(tmin, "tmin", shape), shape, n, ()))
    hi = _float64(_rows(_interval(tmax, "tmax", shape), shape, n, ()))
    TMIN = np.empty(n)
    TMAX = np.empty(n)
    own = o2.dtype == np.float64 and d2.dtype == np.float64 and len(o2) == n and len(d2) == n
    big = n > _SERIAL_RAYS
    intervals = _intervals if big else _intervals_serial
    if own and (n == 0 or intervals(o2, d2, lo, hi, TMIN, TMAX) == 0):
        # float64 rays, one per row, all valid: the kernels read the caller's arrays (never write
        # them), which saves 48 bytes of fresh memory per ray (and its page faults) on every query
        return o2, d2, TMIN, TMAX, shape
    O = np.empty((n, 3))
    D = np.empty((n, 3))
    if big:
        if o2.dtype != d2.dtype:  # one compiled signature per ray dtype
            o2, d2 = _float64(o2), _float64(d2)
        _copy_rays(o2, d2, lo, hi, O, D, TMIN, TMAX)
        return O, D, TMIN, TMAX, shape
    O[:] = o2  # one row broadcasts
    D[:] = d2
    if n and intervals(O, D, lo, hi, TMIN, TMAX):
        bad = ~(TMIN <= TMAX)  # invalid rays also get a harmless origin and direction
        O[bad] = 0.0
        D[bad] = (1.0, 0.0, 0.0)
    return O, D, TMIN, TMAX, shape


@inline_kernel
def _ray_valid(ox, oy, oz, dx, dy, dz, a, b):
    """True when the ray ``(o, d)`` with interval ``[a, b]`` is valid: finite components, a non-zero
    direction and no NaN bound."""
    finite = (abs(ox) < np.inf and abs(oy) < np.inf and abs(oz) < np.inf
              and abs(dx) < np.inf and abs(dy) < np.inf and abs(dz) < np.inf)
    return finite and a == a and b == b and (dx != 0.0 or dy != 0.0 or dz != 0.0)


@inline_kernel
def _ray_ok(o, d, i, a, b):
    """True when ray ``(o[i], d[i])`` with interval ``[a, b]`` is valid (:func:`_ray_valid`)."""
    return _ray_valid(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], a, b)


@parallel_kernel
def _intervals(o, d, lo, hi, TMIN, TMAX):
    """Fill ``TMIN, TMAX`` for rays ``o, d`` (``n`` rows each; ``lo, hi`` 1 or ``n`` rows), giving
    invalid rays an empty interval; return how many rays are invalid."""
    n = o.shape[0]
    one_lo = lo.shape[0] == 1
    one_hi = hi.shape[0] == 1
    bad = 0
    size = RAY_CHUNK * 16
    for c in prange((n + size - 1) // size):
        bad_c = 0
        for i in range(c * size, min(n, (c + 1) * size)):
            a = np.float64(lo[0 if one_lo else i])
            b = np.float64(hi[0 if one_hi else i])
            if _ray_ok(o, d, i, a, b):
                TMIN[i] = a
                TMAX[i] = b
            else:
                TMIN[i] = np.inf
                TMAX[i] = -np.inf
                bad_c += 1
        bad += bad_c
    return bad


@parallel_kernel
def _copy_rays(o, d, lo, hi, O, D, TMIN, TMAX):
    """The float64 copy of a batch: ``O, D`` (``n`` rows) from ``o, d`` (float32 or float64, 1 or
    ``n`` rows each) and ``TMIN, TMAX`` from ``lo, hi`` (1 or ``n`` rows), in one pass; an invalid ray
    gets the empty interval ``[inf, -inf]``, origin 0 and direction ``+x``. Returns how many rays
    are invalid."""
    n = O.shape[0]
    one_o = o.shape[0] == 1
    one_d = d.shape[0] == 1
    one_lo = lo.shape[0] == 1
    one_hi = hi.shape[0] == 1
    bad = 0
    size = RAY_CHUNK * 16
    for c in prange((n + size - 1) // size):
        bad_c = 0
        for i in range(c * size, min(n, (c + 1) * size)):
            io = 0 if one_o else i
            jd = 0 if one_d else i
            ox = np.float64(o[io, 0])
            oy = np.float64(o[io, 1])
            oz = np.float64(o[io, 2])
            dx = np.float64(d[jd, 0])
            dy = np.float64(d[jd, 1])
            dz = np.float64(d[jd, 2])
            a = lo[0 if one_lo else i]
            b = hi[0 if one_hi else i]
            if not _ray_valid(ox, oy, oz, dx, dy, dz, a, b):
                ox = oy = oz = dy = dz = 0.0
                dx = 1.0
                a = np.inf
                b = -np.inf
                bad_c += 1
            O[i, 0] = ox
            O[i, 1] = oy
            O[i, 2] = oz
            D[i, 0] = dx
            D[i, 1] = dy
            D[i, 2] = dz
            TMIN[i] = a
            TMAX[i] = b
        bad += bad_c
    return bad


#: Batches up to this many rays (one parallel chunk) are set up by the serial twin of ``_intervals``:
#: waking the thread pool for one chunk costs more than the work (tens of ms on a loaded machine).
_SERIAL_RAYS = RAY_CHUNK * 16
_intervals_serial = kernel(_intervals.py_func)


def _float64(a):
    """``a`` as a C-contiguous, writeable float64 array (itself when it already is one)."""
    return a if a.dtype == np.float64 else np.ascontiguousarray(a, np.float64)


def _rows(a, shape, n, tail):
    """``a`` (broadcastable to ``shape + tail``) as a C-contiguous, writeable array of 1 or ``n`` rows
    of ``tail``.

    A value shared by every ray (one origin, a scalar interval) stays a single row, so the ray set-up
    kernel reads it without it being copied ``n`` times. The result is always writeable (a read-only
    input is copied): Numba compiles a separate version of every kernel for read-only arrays.
    """
    if a.size == int(np.prod(tail, dtype=np.int64)):  # one value for every ray
        out = a.reshape((1,) + tail)
    elif a.shape == tuple(shape) + tuple(tail):
        out = a.reshape((n,) + tail)
    else:
        out = np.broadcast_to(a, tuple(shape) + tuple(tail)).reshape((n,) + tail)
    out = np.ascontiguousarray(out)
    return out if out.flags.writeable else out.copy()


def _ray_array(value, name):
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover
        raise TypeError(f"{name} must be a float array of shape (..., 3)") from exc
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be a float array of shape (..., 3), got dtype {arr.dtype}")
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {arr.shape}")
    return arr if arr.dtype in (np.float32, np.float64) else arr.astype(np.float64)


def _interval(value, name, shape):
    arr = np.asarray(value)
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be a float or an array of floats, got dtype {arr.dtype}")
    try:
        ok = np.broadcast_shapes(arr.shape, shape) == tuple(shape)
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"{name} of shape {arr.shape} does not broadcast to the ray shape {shape}")
    return arr if arr.dtype in (np.float32, np.float64) else arr.astype(np.float64)
