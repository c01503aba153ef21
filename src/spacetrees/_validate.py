"""Validation at the public boundary: every check names the argument and what was expected."""

from __future__ import annotations

import numpy as np

from numba import prange

from ._config import RAY_CHUNK, inline_kernel, parallel_kernel

DTYPES = ("float32", "float64")


def as_float_array(value, name, *, last_dim=None, ndim=None, allow_nonfinite=False):
    """Return ``value`` as a float64 array after checking its type and shape.

    Raises
    ------
    TypeError
        When ``value`` is not numeric (strings, objects, complex, bool).
    ValueError
        On a wrong shape or, unless ``allow_nonfinite``, NaN or infinite entries.
    """
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise TypeError(f"{name} must be an array of numbers, got {type(value).__name__}") from exc
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be a float (or integer) array, got dtype {arr.dtype}")
    if ndim is not None and arr.ndim != ndim:
        shape = "(n, %d)" % last_dim if last_dim else f"{ndim}-D"
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if last_dim is not None and (arr.ndim < 1 or arr.shape[-1] != last_dim):
        raise ValueError(f"{name} must have shape (..., {last_dim}), got {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not allow_nonfinite and arr.size and not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (found NaN or inf)")
    return arr


def check_dtype(dtype):
    """Normalise a structure precision option to ``np.float32`` or ``np.float64``."""
    name = np.dtype(dtype).name if not isinstance(dtype, str) else dtype
    if name not in DTYPES:
        raise ValueError(f"dtype must be one of {DTYPES}, got {dtype!r}")
    return np.dtype(name).type


def check_options(structure, given, defaults):
    """Raise ``ValueError`` naming the valid options when ``given`` has an unknown key."""
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        valid = ", ".join(sorted(defaults))
        raise ValueError(
            f"unknown option(s) {', '.join(map(repr, unknown))} for structure {structure!r}; "
            f"valid options: {valid}"
        )
    merged = dict(defaults)
    merged.update(given)
    return merged


def check_choice(name, value, choices):
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_int(name, value, minimum=None, maximum=None):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def check_float(name, value, minimum=None):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return value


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
    lo = _rows(_interval(tmin, "tmin", shape), shape, n, ())
    hi = _rows(_interval(tmax, "tmax", shape), shape, n, ())
    TMIN = np.empty(n)
    TMAX = np.empty(n)
    own = o2.dtype == np.float64 and d2.dtype == np.float64 and len(o2) == n and len(d2) == n
    if own and (n == 0 or _intervals(o2, d2, lo, hi, TMIN, TMAX) == 0):
        # float64 rays, one per row, all valid: the kernels read the caller's arrays (never write
        # them), which saves 48 bytes of fresh memory per ray (and its page faults) on every query
        return o2, d2, TMIN, TMAX, shape
    O = np.empty((n, 3))
    D = np.empty((n, 3))
    O[:] = o2  # one row broadcasts
    D[:] = d2
    if n and _intervals(O, D, lo, hi, TMIN, TMAX):
        bad = ~(TMIN <= TMAX)  # invalid rays also get a harmless origin and direction
        O[bad] = 0.0
        D[bad] = (1.0, 0.0, 0.0)
    return O, D, TMIN, TMAX, shape


@inline_kernel
def _ray_ok(o, d, i, a, b):
    """True when ray ``(o[i], d[i])`` with interval ``[a, b]`` is valid: finite components, a
    non-zero direction and no NaN bound."""
    ok = a == a and b == b
    nonzero = False
    for q in range(3):
        x = o[i, q]
        y = d[i, q]
        if not (abs(x) < np.inf and abs(y) < np.inf):
            ok = False
        if y != 0.0:
            nonzero = True
    return ok and nonzero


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
