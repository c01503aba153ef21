"""What every measurement of the bench shares: timing with a warm-up, repeats and medians, Numba threads,
agreement with a reference, and the schema of a result row and of its ray-set entries."""

from __future__ import annotations

import contextlib
import time

import numpy as np


# ---------------------------------------------------------------------------------------- timing
def median(xs):
    """The median of ``xs`` as a float, None when empty."""
    return float(np.median(xs)) if len(xs) else None


def rate(n, seconds):
    """``n`` rays in ``seconds`` as Mrays/s (None without a time)."""
    return n / seconds / 1e6 if seconds else None


def timed(fn, repeats, warmup=1):
    """Run ``fn`` ``warmup`` times untimed, then ``repeats`` times.

    The untimed full-size run lets the allocator settle: glibc serves the first large output arrays
    of a process from fresh ``mmap`` pages (page faults on every first touch) and only raises its
    mmap threshold after freeing them, so the first one or two calls of any peer are slower than
    its steady state. Every peer is timed the same way.

    Returns
    -------
    result
        What the first call returned.
    seconds : list of float
        One per timed run.
    """
    first, seconds = None, []
    for _ in range(warmup):
        first = fn()
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        seconds.append(time.perf_counter() - t0)
        if first is None:
            first = out
        del out
    return first, seconds


def repeat_builds(build, repeats, enough=2.0):
    """Seconds of up to ``repeats`` calls of ``build()`` (which returns its own seconds), stopping
    after one that took over ``enough`` seconds."""
    seconds = []
    for _ in range(repeats):
        seconds.append(build())
        if seconds[-1] > enough:
            break
    return seconds


def effective_threads(threads):
    """``threads``, at most Numba's ``NUMBA_NUM_THREADS``."""
    import numba

    return int(min(threads, numba.config.NUMBA_NUM_THREADS))


@contextlib.contextmanager
def numba_threads(n):
    """Set the Numba thread count for a block (structure builds)."""
    from .. import _config

    previous = _config.set_threads(n)
    try:
        yield
    finally:
        _config.set_threads(previous)


# ---------------------------------------------------------------------------------------- agreement
def agreement(t, prim, t_ref, prim_ref, reference):
    """Hit/miss mismatches and relative ``t`` error of closest hits against a reference.

    Parameters
    ----------
    t, t_ref : (n,) float64
        Hit distances (``inf`` on a miss) here and in the reference.
    prim, prim_ref : (n,) int64
        Triangles hit (``-1`` on a miss).
    reference : str
        The reference's name, recorded in the result.

    Returns
    -------
    dict
        ``hit_mismatches`` (and their fraction, ``only_here``, ``only_reference``), and over the rays
        that both hit: median and largest relative ``t`` error, the count over ``1e-3`` and the fraction
        with another triangle (None where no ray hits on both sides).
    """
    hit, href = prim >= 0, prim_ref >= 0
    out = _mismatches(hit, href, reference)
    both = hit & href
    if both.any():
        rel = np.abs(t[both] - t_ref[both]) / np.maximum(np.abs(t_ref[both]), 1e-30)
        out.update(t_rel_err_median=float(np.median(rel)), t_rel_err_max=float(rel.max()),
                   **{"t_rel_err_over_1e-3": int(np.count_nonzero(rel > 1e-3))},
                   prim_differs_fraction=float(np.mean(prim[both] != prim_ref[both])))
    else:
        out.update(t_rel_err_median=None, t_rel_err_max=None, **{"t_rel_err_over_1e-3": 0}, prim_differs_fraction=None)
    return out


def occlusion_agreement(occ, occ_ref, reference):
    """Mismatches of any-hit answers ((n,) bool each) against a reference (the keys of :func:`agreement`'s counts)."""
    return _mismatches(occ, occ_ref, reference)


def _mismatches(hit, href, reference):
    mism = int(np.count_nonzero(hit != href))
    return {"reference": reference, "rays": int(len(hit)), "hit_mismatches": mism,
            "hit_mismatch_fraction": mism / max(1, len(hit)), "only_here": int(np.count_nonzero(hit & ~href)),
            "only_reference": int(np.count_nonzero(~hit & href))}


def agree(mine, theirs, reference, timed_rays=None):
    """:func:`agreement` of ``(t, prim)`` pairs, or :func:`occlusion_agreement` of bool arrays.

    ``timed_rays`` (indices) picks the reference's answers for the rays actually traced.
    """
    if isinstance(theirs, tuple):
        t_ref, p_ref = theirs if timed_rays is None else (theirs[0][timed_rays], theirs[1][timed_rays])
        return agreement(*mine, t_ref, p_ref, reference)
    return occlusion_agreement(mine, theirs if timed_rays is None else theirs[timed_rays], reference)


# ---------------------------------------------------------------------------------------- rows
def row(scene, m, structure, kind, status, threads):
    """A result row: one structure (``kind="spacetrees"``) or peer (``kind="peer"``) on one scene of ``m`` triangles."""
    return {"scene": scene, "triangles": int(m), "structure": structure, "kind": kind, "status": status,
            "threads": threads, "build_seconds": None, "build_seconds_all": [], "build_ratio_vs_embree": None,
            "nbytes": None, "bytes_per_triangle": None, "info": {}, "rays": {}}


def ray_entry(query, n, seconds):
    """A row's entry for one ray set: ``query`` (``"closest"`` or ``"occluded"``) over ``n`` rays timed ``seconds``."""
    return {"query": query, "n": int(n), "seconds": median(seconds), "seconds_all": seconds,
            "mrays_per_s": rate(n, median(seconds))}


def set_build(row, seconds, threads):
    """Record build ``seconds`` (a list, their median reported) made with ``threads``."""
    row.update(build_seconds=median(seconds), build_seconds_all=seconds, build_threads=threads)


def ratios(row, peer_rows):
    """Add the build ratio against Embree and the Mrays/s ratios against every measured peer to ``row``."""
    for peer_name, pr in peer_rows.items():
        if pr.get("status") != "ok":
            continue
        if peer_name == "embree" and row["build_seconds"] and pr.get("build_seconds"):
            row["build_ratio_vs_embree"] = row["build_seconds"] / pr["build_seconds"]
        for set_name, e in row["rays"].items():
            pe = pr["rays"].get(set_name)
            if e.get("mrays_per_s") and pe and pe.get("mrays_per_s"):
                e[f"ratio_vs_{peer_name}"] = e["mrays_per_s"] / pe["mrays_per_s"]
                if e.get("kernel_mrays_per_s"):
                    e[f"kernel_ratio_vs_{peer_name}"] = e["kernel_mrays_per_s"] / pe["mrays_per_s"]


def status_line(row):
    """The row's status and Mrays/s per ray set, for the progress display."""
    return row["status"] + "".join(f", {k} {e['mrays_per_s']:.2f} Mrays/s" for k, e in row["rays"].items()
                                   if e.get("mrays_per_s"))
