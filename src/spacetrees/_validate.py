"""Validation at the public boundary: every check names the argument and what was expected."""

from __future__ import annotations

import numpy as np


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


def check_cost_split(options, max_leaf):
    """The options every cost-driven tree builder shares: ``method`` (``"sah"`` or ``"median"``),
    ``max_leaf_size`` (1 to ``max_leaf``), ``traversal_cost`` (>= 0) and ``intersection_cost`` (> 0).

    Returns
    -------
    use_sah : bool
    leaf : int
    traversal_cost, intersection_cost : float
    """
    check_choice("method", options["method"], ("sah", "median"))
    leaf = check_int("max_leaf_size", options["max_leaf_size"], 1, max_leaf)
    ct = check_float("traversal_cost", options["traversal_cost"], 0.0)
    ci = check_float("intersection_cost", options["intersection_cost"], 1e-12)
    return options["method"] == "sah", leaf, ct, ci
