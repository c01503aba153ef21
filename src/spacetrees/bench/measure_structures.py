"""Measuring the spacetrees structures: which to run and what they answer, their first (compiling) calls,
guarded builds, and per ray set the public API and kernel throughput, the work counters and the agreement
with the reference peer."""

from __future__ import annotations

import gc
import time
import traceback

import numpy as np

from .._kernels.queries import ANY, CLOSEST, no_outputs
from .._kernels.rays import prepare_rays
from .measure import agree, median, numba_threads, rate, timed
from .rays import QUERIES, camera_rays, strided

#: Rays of the untimed warm-up calls, and the fewest rays a strided subset is timed on.
WARMUP_RAYS = 1024
PROBE_MIN_TRIANGLES = 2000
PROBE_EXPONENT = 1.5
#: The JSON name of each ray query.
_QUERY_NAMES = {"intersect": "closest", "occluded": "occluded"}


def structure_names(wanted=None):
    """The structures to measure: ``wanted`` (checked), else every registered one but ``brute``.

    Parameters
    ----------
    wanted : sequence of str, optional

    Returns
    -------
    list of str

    Raises
    ------
    ValueError
        For a name that is not a registered structure.
    """
    from ..accel import structures

    registered = structures()
    names = [s for s in registered if s != "brute"]
    if wanted:
        unknown = [s for s in wanted if s not in registered]
        if unknown:
            raise ValueError(f"unknown structure(s) {', '.join(unknown)}; registered: {', '.join(names)}")
        names = list(wanted)
    return names


def capabilities(name):
    """The queries structure ``name`` answers (its class's ``CAPABILITIES``)."""
    from ..accel import structure_class

    return structure_class(name).CAPABILITIES


def size_limits(names, limits):
    """Per-structure triangle limits: ``limits`` (from the command line), else the class's ``BENCH_MAX_TRIANGLES``."""
    from ..accel import structure_class

    out = dict(limits)
    for name in names:
        hint = getattr(structure_class(name), "BENCH_MAX_TRIANGLES", None)
        if hint is not None and name not in out:
            out[name] = int(hint)
    return out


def first_calls(names, threads, progress):
    """Time the first build and queries of every structure on a tiny scene (Numba compilation or cache loading).

    Returns
    -------
    dict
        ``name -> {"build_seconds", "intersect_seconds", "occluded_seconds"}`` (the queries the
        structure answers), or ``{"error": reason}``.
    """
    from ..accel import build
    from ..demo import demo_scene

    out = {}
    tiny = demo_scene("cornell")
    O32, D32 = camera_rays(tiny, 16, 16)
    O, D = O32.astype(np.float64), D32.astype(np.float64)
    for name in names:
        progress.step(f"first call {name}")
        caps = capabilities(name)
        try:
            with numba_threads(threads):
                t0 = time.perf_counter()
                acc = build(tiny, name)
                entry = {"build_seconds": time.perf_counter() - t0}
            for query, call in (("intersect", lambda: acc.intersect(O, D, threads=threads)),
                                ("occluded", lambda: acc.occluded(O, D, 0.0, 1.0, threads=threads))):
                if query in caps:
                    t0 = time.perf_counter()
                    call()
                    entry[f"{query}_seconds"] = time.perf_counter() - t0
            if "intersect" in caps:
                acc.intersect(O, D, stats=True, threads=threads)
            out[name] = entry
        except Exception as exc:
            out[name] = {"error": f"{type(exc).__name__}: {exc}"}
            traceback.print_exc()
    return out


def probe_build(name, scene, threads, limit):
    """Guard against builds far over ``limit`` seconds, which cannot be interrupted once started.

    Builds on strided samples of 1/64 and 1/8 of the triangles (those of at least
    ``PROBE_MIN_TRIANGLES``) and extrapolates ``t * (m / m_sample) ** PROBE_EXPONENT`` (a
    conservative, super-linear growth).

    Returns
    -------
    list of dict
        The probes (``triangles``, ``seconds``, ``predicted_seconds``), the last with a ``skip``
        reason when the full build is predicted over ``limit``.
    """
    from ..accel import build
    from ..scene import Scene

    m = scene.n_triangles
    probes = []
    for div in (64, 8):
        k = m // div
        if k < PROBE_MIN_TRIANGLES:
            continue
        idx = strided(m, k)
        sample = Scene(scene.vertices, scene.faces[idx], scene.geom[idx])
        with numba_threads(threads):
            acc = build(sample, name)
        t = acc.build_seconds
        del acc
        predicted = t * (m / k) ** PROBE_EXPONENT
        probe = {"triangles": int(k), "seconds": t, "predicted_seconds": predicted}
        probes.append(probe)
        if predicted > limit:
            probe["skip"] = (f"skipped (build predicted at {predicted:.0f} s from {t:.1f} s on {k} sampled triangles "
                             f"> --max-build-seconds {limit:g})")
            break
    return probes


def measure_structure(row, name, scene, sets, repeats, threads, config, ref, ref_name, say=lambda text: None):
    """Build structure ``name`` over ``scene`` and trace every ray set with it, filling ``row``.

    Parameters
    ----------
    row : dict
        A row of :func:`~spacetrees.bench.measure.row`, filled in place.
    sets : dict
        ``set name -> (O, D, T)``: (n, 3) float32 rays and (n,) float32 ``tmax`` for an occlusion
        query, None for closest hits.
    repeats, threads : int
    config : dict
        The bench configuration (``max_build_seconds``, ``max_query_seconds``, ``stats_rays``).
    ref : dict
        ``peer -> set name -> (t, prim) or occluded``: the reference answers.
    ref_name : str or None
        The peer in ``ref`` to agree with.
    say : callable
        Progress messages.
    """
    from ..accel import build

    probes = probe_build(name, scene, threads, float(config["max_build_seconds"]))
    if probes:
        row["build_probes"] = probes
        if probes[-1].get("skip"):
            row["status"] = probes[-1]["skip"]
            return
    seconds, acc = [], None
    for _ in range(repeats):
        acc = None
        gc.collect()
        with numba_threads(threads):
            acc = build(scene, name)
        seconds.append(acc.build_seconds)
        if sum(seconds) > 2.0:
            break
    info = acc.info()
    row.update(build_seconds=median(seconds), build_seconds_all=seconds, nbytes=int(acc.nbytes),
               bytes_per_triangle=acc.nbytes / max(1, scene.n_triangles), build_threads=threads,
               info={k: v for k, v in info.items() if k not in ("structure", "triangles", "build_seconds")})
    caps = capabilities(name)
    limit = float(config["max_query_seconds"])
    for set_name, (O32, D32, T32) in sets.items():
        query = QUERIES[set_name]
        if query not in caps:
            row["rays"][set_name] = {"query": _QUERY_NAMES[query], "n": int(len(O32)),
                                     "status": f"skipped ({name} has no {query} query)"}
            continue
        say(f"{set_name} rays (built in {row['build_seconds']:.2f} s)")
        row["rays"][set_name] = _trace(acc, set_name, O32, D32, T32 is not None, repeats, threads, config, limit,
                                       ref, ref_name)
    del acc


def _trace(acc, set_name, O32, D32, occl, repeats, threads, config, limit, ref, ref_name):
    """One ray set's entry: estimate, counters, timed runs (API, kernel) and agreement."""
    O, D = O32.astype(np.float64), D32.astype(np.float64)
    n = len(O)
    w = strided(n, WARMUP_RAYS)
    for _ in range(2):  # the first call also computes per-structure caches (normals) and touches the layout
        t0 = time.perf_counter()
        if occl:
            acc.occluded(O[w], D[w], 0.0, 1.0, threads=threads)
        else:
            acc.intersect(O[w], D[w], threads=threads)
    per_ray = max((time.perf_counter() - t0) / max(1, len(w)), 1e-12)
    e = {"query": "occluded" if occl else "closest", "n": int(n), "estimated_seconds": per_ray * n}
    # counters on an evenly strided subset (smaller when the structure is very slow on this scene)
    sub = strided(n, min(int(config["stats_rays"]), max(WARMUP_RAYS, int(limit / 6 / per_ray))))
    t_stats = time.perf_counter()
    if occl:
        _, st = acc.occluded(O[sub], D[sub], 0.0, 1.0, stats=True, threads=threads)
    else:
        _, st = acc.intersect(O[sub], D[sub], stats=True, threads=threads)
    summary = st.summary()
    e.update(stats_rays=int(len(sub)), nodes_per_ray=summary["nodes"], tests_per_ray=summary["tests"],
             mailbox_skips_per_ray=summary["mailbox_skips"])
    del st
    # the counter run saw many more rays than the warm-up (whose time is mostly the fixed cost of a call):
    # a better estimate of the cost per ray
    per_ray = max((time.perf_counter() - t_stats) / max(1, len(sub)), 1e-12) if len(sub) >= 8 * len(w) else \
        max(per_ray, (time.perf_counter() - t_stats) / max(1, len(sub)))
    if limit <= 0:
        e["status"] = "skipped (--max-query-seconds 0)"
        return e
    # timed runs (public API, then the kernel alone) within about `limit` seconds in all: all the rays when a
    # run fits in a quarter of it, else an evenly strided subset that does (reported as such)
    subset = strided(n, max(WARMUP_RAYS, int(limit / 4 / per_ray))) if per_ray * n * 4 > limit else None
    if subset is not None and len(subset) >= n:
        subset = None
    if subset is not None:
        O, D = np.ascontiguousarray(O[subset]), np.ascontiguousarray(D[subset])
        e["timed_rays"] = int(len(O))
        e["subset"] = (f"timed on {len(O)} strided rays of {n} (a full run was estimated at "
                       f"{per_ray * n:.0f} s, over a quarter of --max-query-seconds {limit:g})")
    m = len(O)
    reps = max(1, min(repeats, int(limit / 2.5 / (per_ray * m))))
    if occl:
        result, secs = timed(lambda: acc.occluded(O, D, 0.0, 1.0, threads=threads), reps)
        e["hit_fraction"] = float(np.mean(result))
    else:
        result, secs = timed(lambda: acc.intersect(O, D, threads=threads), reps)
        e["hit_fraction"] = float(np.mean(result.prim >= 0))
        result = (result.t, result.prim)
    e.update(seconds=median(secs), seconds_all=secs, mrays_per_s=rate(m, median(secs)))
    # the traversal kernel alone: rays validated beforehand, no result packaging
    P = prepare_rays(O, D, 0.0, 1.0 if occl else np.inf)
    none = np.zeros((0, 3), np.int64)
    none_f, none_i = no_outputs()
    if occl:
        out_p = np.empty(m, np.int64)

        def kern():
            acc._run(ANY, threads, *P[:4], none_f, out_p, none_f, none_f, none_i, none)
    else:
        bufs = (np.empty(m), np.empty(m, np.int64), np.empty(m), np.empty(m))

        def kern():
            acc._run(CLOSEST, threads, *P[:4], *bufs, none_i, none)
    _, ksecs = timed(kern, reps)
    e.update(kernel_seconds=median(ksecs), kernel_seconds_all=ksecs, kernel_mrays_per_s=rate(m, median(ksecs)))

    # agreement with the reference peer (on the timed rays)
    if ref_name is not None and set_name in ref.get(ref_name, {}):
        e["agreement"] = agree(result, ref[ref_name][set_name], ref_name, subset)
    return e
