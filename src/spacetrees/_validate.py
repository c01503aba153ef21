"""Validation at the public boundary: every check names the argument and what was expected."""

from __future__ import annotations

import numpy as np

from ._config import kernel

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
        Contiguous rays. Rays with a NaN/inf component or a zero direction are *invalid*: they are
        given ``tmax = -inf`` so that every kernel reports a miss for them.
    TMIN, TMAX : (n,) float64
    shape : tuple
        The broadcast ray shape (``...``) for reshaping results.
    """
    o = _ray_array(origins, "origins")
    d = _ray_array(directions, "directions")
    try:
        o, d = np.broadcast_arrays(o, d)
    except ValueError:
        raise ValueError(
            f"origins {o.shape} and directions {d.shape} do not broadcast to a common (..., 3) shape"
        ) from None
    shape = o.shape[:-1]
    tmin_a = _interval(tmin, "tmin", shape)
    tmax_a = _interval(tmax, "tmax", shape)
    O = np.ascontiguousarray(o.reshape(-1, 3), dtype=np.float64)
    D = np.ascontiguousarray(d.reshape(-1, 3), dtype=np.float64)
    if not O.flags.writeable or np.shares_memory(O, origins if isinstance(origins, np.ndarray) else O[:0]):
        O = O.copy()
    if not D.flags.writeable or np.shares_memory(D, directions if isinstance(directions, np.ndarray) else D[:0]):
        D = D.copy()
    TMIN = _flat_interval(tmin_a)
    TMAX = _flat_interval(tmax_a)
    if len(O):
        _sanitize(O, D, TMIN, TMAX)
    return O, D, TMIN, TMAX, shape


def _flat_interval(a):
    if a.ndim == 0 or a.strides == (0,) * a.ndim:  # a broadcast scalar
        return np.full(a.size, float(a.reshape(-1)[0]) if a.size else 0.0)
    return np.array(a.reshape(-1), dtype=np.float64)


@kernel
def _sanitize(O, D, TMIN, TMAX):
    """Give invalid rays (NaN/inf component, zero direction, NaN interval) an empty interval."""
    for i in range(O.shape[0]):
        ok = TMIN[i] == TMIN[i] and TMAX[i] == TMAX[i]
        nonzero = False
        for q in range(3):
            if not (abs(O[i, q]) < np.inf and abs(D[i, q]) < np.inf):
                ok = False
            if D[i, q] != 0.0:
                nonzero = True
        if not (ok and nonzero):
            O[i, 0] = 0.0
            O[i, 1] = 0.0
            O[i, 2] = 0.0
            D[i, 0] = 1.0
            D[i, 1] = 0.0
            D[i, 2] = 0.0
            TMIN[i] = np.inf
            TMAX[i] = -np.inf


def _ray_array(value, name):
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover
        raise TypeError(f"{name} must be a float array of shape (..., 3)") from exc
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be a float array of shape (..., 3), got dtype {arr.dtype}")
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {arr.shape}")
    return arr.astype(np.float64, copy=False)


def _interval(value, name, shape):
    arr = np.asarray(value)
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be a float or an array of floats, got dtype {arr.dtype}")
    try:
        return np.broadcast_to(arr.astype(np.float64), shape)
    except ValueError:
        raise ValueError(f"{name} of shape {arr.shape} does not broadcast to the ray shape {shape}") from None
