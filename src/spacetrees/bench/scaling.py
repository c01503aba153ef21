"""``spacetrees bench --scaling``: how build time, memory and cost per ray grow with the scene (slide 8's O(log n)).

The lecture claims that a hierarchy answers a ray in O(log n) of the scene's ``n`` triangles. This
study measures it: for every structure and for scenes of the *same kind* at growing tessellation
(:data:`FAMILIES`; 1k to 10M triangles by default), it records

* the build time (median of ``repeats`` builds, one at the largest sizes), with the threads it used;
* the memory: ``accel.nbytes`` and the process's peak resident set size during the build (Linux'
  ``VmHWM``, reset through ``/proc/self/clear_refs`` before each build), also as the growth over the
  resident size before it;
* ns per ray of closest-hit queries on the *same* rays at every size (camera rays of a fixed view and
  random rays drawn once in the family's fixed bounds), with 1 thread and with ``threads`` threads,
  medians of ``repeats`` timed runs after an untimed one, and beside them the nodes (or cells) visited
  and the triangle tests per ray (``stats=True``);

and fits each curve (:func:`fit_build`, :func:`fit_per_ray`): build time as ``C * n**a`` (least squares
of ``log t`` on ``log n``) and as ``c * n log n``; time and work per ray as ``a*log(n) + b``,
``c*n**(1/3) + d`` and ``k*n**e``, the better model being the one of the smaller relative residual.

Sizes are guarded before they are built: a structure is skipped at a size where its build, predicted
from the last size it built (``t * (n / n_last) ** 1.3``), exceeds ``max_build_seconds``, where its
peak memory, predicted the same way (linearly, from the growth of the peak RSS), exceeds
``max_memory_gb``, or above its ``BENCH_MAX_TRIANGLES``; ``brute`` traces a strided subset of the rays
(``brute_rays``) and stops where ``n * rays`` exceeds ``brute_max_work``. Every skip is recorded with
its reason.

Results go to ``OUT/scaling.json`` and ``OUT/scaling.png`` (:func:`plot_scaling`), and a table to the
terminal (:func:`format_scaling`). ``benchmarks/scaling.py`` runs the same study as a script.
"""

from __future__ import annotations

import gc
import json
import math
import os
import time
from pathlib import Path

import numpy as np

#: Scene families: the same kind of scene at every size.
FAMILIES = ("torus", "stadium")
#: Default sizes (triangles), about three per decade.
DEFAULT_SIZES = (1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000, 10_000_000)
QUICK_SIZES = (1_000, 3_000, 10_000, 30_000, 100_000)
#: Build time is extrapolated from the last size with this exponent (conservative: most builds are ~n log n;
#: the BSP tree's autopartition grows faster, :data:`GUARD_EXPONENTS`).
BUILD_GUARD_EXPONENT = 1.3
GUARD_EXPONENTS = {"bsp": 2.0}
#: The untimed first builds run on a torus of this many triangles too (see :func:`run_scaling`).
WARMUP_TRIANGLES = 20_000
#: Builds are also fitted over the sizes from this many triangles (about 100k) up only (``build_large``), where the
#: fixed costs of a build (allocation, the first parallel region) no longer count.
LARGE = 90_000
#: The per-ray models of :func:`fit_per_ray`.
PER_RAY_MODELS = ("a*log(n)+b", "c*n^(1/3)+d", "k*n^e")
_TORUS_R, _TORUS_r = 1.0, 0.35


# ---------------------------------------------------------------------------------------- scenes
def torus(triangles):
    """A closed torus (major radius 1, minor 0.35) of about ``triangles`` near-equilateral triangles.

    A uniform surface: the same shape at every size, only the tessellation grows, so the camera rays
    of :func:`family_view` and random rays in :func:`family_bounds` are the same rays at every size.

    Parameters
    ----------
    triangles : int
        At least 8; the result has ``2 * nu * nv`` triangles, ``nu = round(nv * R / r)``.

    Returns
    -------
    Scene
    """
    from ..scene import Scene

    ratio = _TORUS_R / _TORUS_r
    nv = max(2, int(round(math.sqrt(triangles / (2 * ratio)))))
    nu = max(3, int(round(triangles / (2 * nv))))
    u = np.arange(nu) * (2 * np.pi / nu)
    v = np.arange(nv) * (2 * np.pi / nv)
    U, V = np.meshgrid(u, v, indexing="ij")
    rad = _TORUS_R + _TORUS_r * np.cos(V)
    verts = np.stack([rad * np.cos(U), rad * np.sin(U), _TORUS_r * np.sin(V)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * nv + j).ravel()
    b = (((i + 1) % nu) * nv + j).ravel()
    c = (((i + 1) % nu) * nv + (j + 1) % nv).ravel()
    d = (i * nv + (j + 1) % nv).ravel()
    faces = np.empty((2 * len(a), 3), np.int64)
    faces[0::2] = np.stack([a, b, c], 1)
    faces[1::2] = np.stack([a, c, d], 1)
    return Scene(verts, faces, names=["torus"])


def family_scene(family, triangles):
    """The scene of ``family`` (:data:`FAMILIES`) with about ``triangles`` triangles.

    ``torus``: :func:`torus`. ``stadium``: ``demo_scene("stadium", triangles=...)``, the lecture's
    teapot in a stadium, whose teapot is tessellated finer as ``triangles`` grows (the stadium keeps its
    ~2,500 large triangles), so its size steps are coarser (the teapot's patch subdivision).
    """
    if family == "torus":
        return torus(triangles)
    if family == "stadium":
        from ..demo import demo_scene

        return demo_scene("stadium", triangles=max(1000, int(triangles)))
    raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")


def family_bounds(family):
    """Fixed bounds ``(lo, hi)`` of the family (the same at every size): where random rays start."""
    if family == "torus":
        e = _TORUS_R + _TORUS_r
        return np.array([-e, -e, -_TORUS_r]), np.array([e, e, _TORUS_r])
    return family_scene(family, 1000).bounds


def family_view(family):
    """The fixed camera view ``{"eye", "target", "fov"}`` of the family."""
    if family == "torus":
        return {"eye": (1.9, -2.3, 1.6), "target": (0.0, 0.0, 0.0), "fov": 45.0}
    return dict(family_scene(family, 1000).default_view)


def family_rays(family, camera, n_random, seed=0):
    """The study's rays, the same at every size of ``family``.

    Returns
    -------
    dict
        ``"camera"``: ``(O, D)`` pinhole rays of :func:`family_view`, ``camera = (W, H)``;
        ``"random"``: ``n_random`` rays, origins uniform in :func:`family_bounds`, directions uniform
        on the sphere. Float32-rounded, stored float64.
    """
    from ..camera import Camera

    view = family_view(family)
    cam = Camera(view["eye"], view["target"], fov=view.get("fov", 45.0), width=camera[0], height=camera[1])
    O, D = cam.rays()
    rng = np.random.default_rng(seed)
    lo, hi = family_bounds(family)
    Or = rng.uniform(lo, hi, (n_random, 3))
    Dr = rng.normal(size=(n_random, 3))
    Dr /= np.linalg.norm(Dr, axis=1, keepdims=True)

    def f32(x):
        return np.ascontiguousarray(np.asarray(x, np.float32).reshape(-1, 3), np.float64)

    return {"camera": (f32(O), f32(D)), "random": (f32(Or), f32(Dr))}


# ---------------------------------------------------------------------------------------- fits
def _lstsq(X, y):
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coef


def _rel_residual(pred, y):
    """RMS of ``pred / y - 1``: a residual comparable between models and curves."""
    pred, y = np.asarray(pred, float), np.asarray(y, float)
    return float(np.sqrt(np.mean((pred / y - 1.0) ** 2)))


def _clean(n, y):
    n, y = np.asarray(n, float), np.asarray(y, float)
    ok = np.isfinite(n) & np.isfinite(y) & (n > 1) & (y > 0)
    return n[ok], y[ok]


def fit_build(n, seconds):
    """Fit build times: ``C * n**a`` (least squares of ``log t`` on ``log n``) and ``c * n log n``.

    Parameters
    ----------
    n : (k,) array_like
        Triangles.
    seconds : (k,) array_like
        Build seconds (non-positive or non-finite entries are left out).

    Returns
    -------
    dict or None
        ``a`` and ``C`` with ``residual_power`` (relative RMS), ``c`` of ``c * n log2 n`` with
        ``residual_nlogn``, ``better`` (``"n^a"`` or ``"n log n"``) and ``points``; None with fewer
        than 3 points.
    """
    n, t = _clean(n, seconds)
    if len(n) < 3:
        return None
    a, logC = _lstsq(np.column_stack([np.log(n), np.ones_like(n)]), np.log(t))
    C = float(np.exp(logC))
    res_pow = _rel_residual(C * n ** a, t)
    nlogn = n * np.log2(n)
    c = float(np.exp(np.mean(np.log(t) - np.log(nlogn))))  # least squares of log t - log(n log n)
    res_nlogn = _rel_residual(c * nlogn, t)
    return {"model": "C*n^a", "a": float(a), "C": C, "residual_power": res_pow, "c": c,
            "residual_nlogn": res_nlogn, "better": "n^a" if res_pow <= res_nlogn else "n log n",
            "points": int(len(n))}


def fit_per_ray(n, y):
    """Fit a per-ray cost (ns, nodes or tests per ray) against ``n`` with three two-parameter models.

    ``a*log(n) + b`` and ``c*n**(1/3) + d`` by linear least squares on ``y``; ``k*n**e`` by least
    squares of ``log y`` on ``log n``. Each gets its relative RMS residual (``pred / y - 1``), and the
    one with the smallest is ``best``.

    Parameters
    ----------
    n, y : (k,) array_like

    Returns
    -------
    dict or None
        ``models``: name -> ``{"params": {...}, "residual": float}``; ``best``: a name of
        :data:`PER_RAY_MODELS`; ``e`` (the exponent of the power fit) and ``points``. None with fewer than
        3 points.
    """
    n, y = _clean(n, y)
    if len(n) < 3:
        return None
    models = {}
    a, b = _lstsq(np.column_stack([np.log(n), np.ones_like(n)]), y)
    models["a*log(n)+b"] = {"params": {"a": float(a), "b": float(b)},
                            "residual": _rel_residual(a * np.log(n) + b, y)}
    c, d = _lstsq(np.column_stack([np.cbrt(n), np.ones_like(n)]), y)
    models["c*n^(1/3)+d"] = {"params": {"c": float(c), "d": float(d)},
                             "residual": _rel_residual(c * np.cbrt(n) + d, y)}
    e, logk = _lstsq(np.column_stack([np.log(n), np.ones_like(n)]), np.log(y))
    k = float(np.exp(logk))
    models["k*n^e"] = {"params": {"k": k, "e": float(e)}, "residual": _rel_residual(k * n ** e, y)}
    best = min(models, key=lambda m: models[m]["residual"])
    return {"models": models, "best": best, "e": float(e), "points": int(len(n))}


# ---------------------------------------------------------------------------------------- memory
def _status_kb(key):
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def release_free_memory():
    """Hand freed heap memory back to the system (glibc's ``malloc_trim``), so that the resident size before
    a build is not inflated by the previous build's freed arrays; False where it is not available."""
    try:
        import ctypes

        return bool(ctypes.CDLL("libc.so.6").malloc_trim(0))
    except (OSError, AttributeError):
        return False


def rss_bytes():
    """The process's resident set size now (bytes; None off Linux)."""
    kb = _status_kb("VmRSS")
    return None if kb is None else kb * 1024


def reset_peak_rss():
    """Reset the process's peak RSS (``VmHWM``) to its current RSS; False where the kernel does not allow it."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def peak_rss_bytes():
    """The process's peak resident set size (``VmHWM``, bytes) since start or :func:`reset_peak_rss`."""
    kb = _status_kb("VmHWM")
    if kb is None:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return kb * 1024


# ---------------------------------------------------------------------------------------- the study
def make_scaling_config(families=("torus",), sizes=DEFAULT_SIZES, structures=None, threads=2, repeats=3,
                        camera=(256, 256), random_rays=65536, seed=0, max_build_seconds=120.0,
                        max_memory_gb=6.0, max_query_seconds=30.0, brute_rays=4096, brute_max_work=5e8,
                        once_above=2_000_000, out="bench-results", plot=True, progress=True, quick=False):
    """The study's configuration (see the module docstring), checked.

    Parameters
    ----------
    families : sequence of str
        Of :data:`FAMILIES`.
    sizes : sequence of int
        Triangles (about: each family rounds to its tessellation).
    structures : sequence of str, optional
        Default: every registered structure, ``brute`` included.
    threads : int
        The multi-threaded runs' Numba threads (every set is also timed with 1 thread); builds use it too.
    repeats : int
        Builds and timed runs per measurement (median); builds above ``once_above`` triangles run once.
    camera : (int, int)
        Camera rays ``W x H``.
    random_rays : int
    max_build_seconds, max_memory_gb : float
        The guards of the module docstring.
    max_query_seconds : float
        A set whose full run is estimated over this is timed on an evenly strided subset (reported).
    brute_rays, brute_max_work : int, float
        ``brute`` traces at most ``brute_rays`` strided rays and stops where ``n * brute_rays > brute_max_work``.

    Returns
    -------
    dict

    Raises
    ------
    ValueError
        For an unknown family or structure, or a non-positive count.
    """
    from .measure_structures import structure_names
    from ..accel import structures as registered

    families = list(families)
    for f in families:
        if f not in FAMILIES:
            raise ValueError(f"families must be among {', '.join(FAMILIES)}, got {f!r}")
    names = structure_names(structures) if structures else list(registered())
    sizes = sorted({int(s) for s in sizes})
    if not sizes or sizes[0] < 8:
        raise ValueError(f"sizes must be at least 8 triangles, got {sizes}")
    for key, value in (("threads", threads), ("repeats", repeats), ("random_rays", random_rays),
                       ("brute_rays", brute_rays)):
        if int(value) < 1:
            raise ValueError(f"{key} must be >= 1, got {value}")
    return {"families": families, "sizes": sizes, "structures": names, "threads": int(threads),
            "thread_counts": sorted({1, int(threads)}), "repeats": int(repeats), "camera": tuple(camera),
            "random_rays": int(random_rays), "seed": int(seed), "max_build_seconds": float(max_build_seconds),
            "max_memory_gb": float(max_memory_gb), "max_query_seconds": float(max_query_seconds),
            "brute_rays": int(brute_rays), "brute_max_work": float(brute_max_work), "once_above": int(once_above),
            "out": str(out), "plot": bool(plot), "progress": bool(progress), "quick": bool(quick)}


def _guard(name, n, last, config, cls):
    """The reason to skip structure ``name`` at ``n`` triangles (None: build it), from its ``last`` measured size."""
    limit = getattr(cls, "BENCH_MAX_TRIANGLES", None) if name != "bsp" else None
    if limit is not None and n > limit:
        return f"above its BENCH_MAX_TRIANGLES ({limit:,})"
    if name == "brute" and n * config["brute_rays"] > config["brute_max_work"]:
        return (f"n x rays = {n:,} x {config['brute_rays']:,} over {config['brute_max_work']:.0e} "
                f"triangle tests per run (brute force costs n per ray)")
    if last is None:
        return None
    ratio = n / last["triangles"]
    if last.get("build_seconds"):
        predicted = last["build_seconds"] * ratio ** GUARD_EXPONENTS.get(name, BUILD_GUARD_EXPONENT)
        if predicted > config["max_build_seconds"]:
            return (f"build predicted at {predicted:.0f} s from {last['build_seconds']:.1f} s at "
                    f"{last['triangles']:,} triangles, over max_build_seconds {config['max_build_seconds']:g}")
    grow = max(last.get("peak_rss_growth") or 0, last.get("nbytes") or 0)
    if grow:
        predicted = grow * ratio
        if predicted > config["max_memory_gb"] * 2**30:
            return (f"peak memory predicted at {predicted / 2**30:.1f} GiB from {grow / 2**30:.2f} GiB at "
                    f"{last['triangles']:,} triangles, over max_memory_gb {config['max_memory_gb']:g}")
    return None


def _time_set(acc, O, D, threads, repeats, max_seconds):
    """Median ns per ray of ``acc.intersect`` over ``(O, D)`` (one untimed run first), and the rays timed."""
    from .measure import timed
    from .rays import strided

    probe = strided(len(O), 1024)
    t0 = time.perf_counter()
    acc.intersect(O[probe], D[probe], threads=threads)
    per_ray = (time.perf_counter() - t0) / len(probe)
    sub = None
    if per_ray * len(O) > max_seconds:
        sub = strided(len(O), max(1024, int(max_seconds / per_ray)))
        O, D = np.ascontiguousarray(O[sub]), np.ascontiguousarray(D[sub])
    _, secs = timed(lambda: acc.intersect(O, D, threads=threads), repeats)
    return {"ns_per_ray": float(np.median(secs)) / len(O) * 1e9, "ns_per_ray_all": [s / len(O) * 1e9 for s in secs],
            "timed_rays": int(len(O))}


def measure_one(name, scene, rays, config, say=lambda text: None):
    """Build ``name`` over ``scene`` and measure it: one row of the study (see the module docstring)."""
    from ..accel import build
    from .measure import numba_threads
    from .rays import strided

    n = scene.n_triangles
    reps = 1 if n > config["once_above"] else config["repeats"]
    row = {"structure": name, "triangles": int(n), "status": "ok", "build_threads": config["threads"]}
    seconds, acc = [], None
    for k in range(reps):
        acc = None
        gc.collect()
        release_free_memory()
        base = rss_bytes()
        ok = reset_peak_rss()
        with numba_threads(config["threads"]):
            acc = build(scene, name)
        seconds.append(float(acc.build_seconds))
        if k == 0:
            peak = peak_rss_bytes()
            row.update(rss_before=base, peak_rss=peak, peak_rss_reset=ok,
                       peak_rss_growth=(peak - base) if (ok and base is not None and peak is not None) else None)
        if sum(seconds) > 4 * config["max_build_seconds"] / 10:
            break
    row.update(build_seconds=float(np.median(seconds)), build_seconds_all=seconds, nbytes=int(acc.nbytes),
               bytes_per_triangle=acc.nbytes / max(1, n))
    say(f"{name} n={n:,}: built in {row['build_seconds']:.2f} s, {acc.nbytes / 1e6:.1f} MB")
    row["rays"] = {}
    for set_name, (O, D) in rays.items():
        if name == "brute":
            sub = strided(len(O), config["brute_rays"])
            O, D = np.ascontiguousarray(O[sub]), np.ascontiguousarray(D[sub])
        e = {"rays": int(len(O))}
        # the counters on all the rays, or on an evenly strided subset where that would take too long
        probe = strided(len(O), 1024)
        t0 = time.perf_counter()
        acc.intersect(O[probe], D[probe], threads=config["threads"])
        per_ray = (time.perf_counter() - t0) / len(probe)
        sub = strided(len(O), max(1024, int(config["max_query_seconds"] / per_ray))) \
            if per_ray * len(O) > config["max_query_seconds"] else slice(None)
        hits, st = acc.intersect(O[sub], D[sub], stats=True, threads=config["threads"])
        e["stats_rays"] = int(len(st.nodes))
        e.update(nodes_per_ray=float(st.nodes.mean()), tests_per_ray=float(st.tests.mean()),
                 hit_fraction=float(np.mean(hits.prim >= 0)))
        del hits, st
        for th in config["thread_counts"]:
            e[f"threads_{th}"] = _time_set(acc, O, D, th, config["repeats"], config["max_query_seconds"])
        row["rays"][set_name] = e
        say(f"{name} n={n:,} {set_name}: " + ", ".join(f"{e[f'threads_{th}']['ns_per_ray']:.0f} ns/ray ({th} thr)"
                                                         for th in config["thread_counts"])
            + f", {e['nodes_per_ray']:.1f} nodes, {e['tests_per_ray']:.1f} tests")
    acc = None
    gc.collect()
    return row


def fits(rows, thread_counts):
    """Per structure, the fitted models of :func:`fit_build` and :func:`fit_per_ray` over the measured rows of one family."""
    out = {}
    for name in dict.fromkeys(r["structure"] for r in rows):
        ok = [r for r in rows if r["structure"] == name and r["status"] == "ok"]
        n = [r["triangles"] for r in ok]
        big = [r for r in ok if r["triangles"] >= LARGE]
        f = {"max_triangles": max(n) if n else None, "build": fit_build(n, [r["build_seconds"] for r in ok]),
             "build_large": fit_build([r["triangles"] for r in big], [r["build_seconds"] for r in big]),
             "nbytes": fit_build(n, [r["nbytes"] for r in ok]),
             "peak_rss_growth": fit_build(n, [r.get("peak_rss_growth") or np.nan for r in ok])}
        for set_name in ("camera", "random"):
            have = [r for r in ok if set_name in r.get("rays", {})]
            nn = [r["triangles"] for r in have]
            g = {"nodes": fit_per_ray(nn, [r["rays"][set_name]["nodes_per_ray"] for r in have]),
                 "tests": fit_per_ray(nn, [r["rays"][set_name]["tests_per_ray"] for r in have])}
            for th in thread_counts:
                g[f"ns_threads_{th}"] = fit_per_ray(nn, [r["rays"][set_name][f"threads_{th}"]["ns_per_ray"]
                                                         for r in have])
            f[set_name] = g
        out[name] = f
    return out


def run_scaling(config, checkpoint=None):
    """Run the study of ``config`` (:func:`make_scaling_config`); ``checkpoint(results)`` is called with
    the partial results after every size.

    Returns
    -------
    dict
        ``config``, ``machine`` (:func:`~spacetrees.bench.machine_info`), ``families``: per family its
        ``sizes`` (requested -> actual triangles), ``rows`` (one per structure and size, ``status`` "ok" or
        the skip reason), ``stopped`` (structure -> why it goes no further) and ``fits`` (:func:`fits`);
        ``load`` (1-minute load averages at the start and end), ``created``, ``seconds``.
    """
    from ..accel import build, structure_class
    from ..demo import demo_scene
    from .machine import machine_info
    from .measure import numba_threads

    t_start = time.perf_counter()
    say = print if config["progress"] else (lambda text: None)
    results = {"created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "config": dict(config),
               "machine": machine_info(config["threads"]), "load": {"start": os.getloadavg()}, "families": {}}
    # the first (compiling or cache-loading) build and queries of every structure, untimed
    # (on a torus of WARMUP_TRIANGLES too: some builds switch to other, parallel, kernels above a few
    # thousand triangles; the BSP tree only on the tiny scene, its build is slow)
    say("first calls (compiling or loading the kernels), untimed")
    O, D = family_rays("torus", (8, 8), 64)["camera"]
    warm = min(WARMUP_TRIANGLES, max(config["sizes"]))
    for name in config["structures"]:
        for tiny in (demo_scene("cornell"), None if name in ("bsp", "brute") else torus(warm)):
            if tiny is None:
                continue
            with numba_threads(config["threads"]):
                acc = build(tiny, name)
            for th in config["thread_counts"]:
                acc.intersect(O, D, threads=th)
            acc.intersect(O, D, stats=True, threads=config["threads"])
            acc = None
    for family in config["families"]:
        rays = family_rays(family, config["camera"], config["random_rays"], config["seed"])
        fam = {"sizes": {}, "rows": [], "stopped": {}, "load": []}
        last = {}
        for size in config["sizes"]:
            if all(name in fam["stopped"] for name in config["structures"]):
                break
            scene = family_scene(family, size)
            n = scene.n_triangles
            fam["sizes"][str(size)] = int(n)
            fam["load"].append((int(n), os.getloadavg()[0]))
            say(f"== {family}: {n:,} triangles (asked {size:,}), load {os.getloadavg()[0]:.1f}")
            for name in config["structures"]:
                if name in fam["stopped"]:
                    continue
                reason = _guard(name, n, last.get(name), config, structure_class(name))
                if reason is not None:
                    fam["stopped"][name] = f"stops before {n:,} triangles: {reason}"
                    fam["rows"].append({"structure": name, "triangles": int(n), "status": f"skipped: {reason}"})
                    say(f"{name}: skipped ({reason})")
                    continue
                try:
                    r = measure_one(name, scene, rays, config, say)
                except MemoryError as exc:
                    r = {"structure": name, "triangles": int(n), "status": f"failed: MemoryError {exc}"}
                    fam["stopped"][name] = f"stops at {n:,} triangles: out of memory"
                fam["rows"].append(r)
                if r["status"] == "ok":
                    last[name] = r
            del scene
            gc.collect()
            if checkpoint is not None:  # partial results after every size (a long run may be cut short)
                fam["fits"] = fits(fam["rows"], config["thread_counts"])
                results["families"][family] = fam
                checkpoint(results)
        for name in config["structures"]:
            if name not in fam["stopped"]:
                fam["stopped"][name] = "reached the largest size asked for"
        fam["fits"] = fits(fam["rows"], config["thread_counts"])
        results["families"][family] = fam
    results["load"]["end"] = os.getloadavg()
    results["partial"] = False
    results["seconds"] = time.perf_counter() - t_start
    return results


# ---------------------------------------------------------------------------------------- report
def _fmt_fit(f):
    if not f:
        return "-"
    return f"{f['best']} ({f['models'][f['best']]['residual']:.0%}), e={f['e']:.2f}"


def _ends(rows, get):
    vals = [(r["triangles"], get(r)) for r in rows]
    vals = [(n, v) for n, v in vals if v is not None]
    if not vals:
        return "-"
    (_, v0), (_, v1) = vals[0], vals[-1]
    return f"{v0:.3g} -> {v1:.3g}"


def format_scaling(results):
    """The study as plain-text tables: per family and structure, where it stopped, the build fit, the
    memory, and per ray set the ns per ray (1 thread and the most threads), nodes and tests, with the
    best per-ray model, its relative residual and the power-law exponent ``e``."""
    cfg = results["config"]
    m = results["machine"]
    lines = [f"Scaling study: {m.get('cpu')}, {m.get('cores')} cores, builds with {cfg['threads']} threads, "
             f"load {results['load']['start'][0]:.1f} at the start, {results['load']['end'][0]:.1f} at the end, "
             f"{results['seconds']:.0f} s"]
    thr = cfg["thread_counts"]
    for family, fam in results["families"].items():
        lines.append("")
        lines.append(f"== {family}: sizes {', '.join(f'{v:,}' for v in fam['sizes'].values())} triangles; "
                     f"{cfg['camera'][0]}x{cfg['camera'][1]} camera rays, {cfg['random_rays']:,} random rays")
        lines.append(f"{'structure':12s} {'max n':>10s} {'build n^a':>9s} {'better':>8s} {'resid':>6s} "
                     f"{'a>=100k':>7s} {'B/tri':>7s} {'peak B/tri':>10s}  stopped")
        for name, f in fam["fits"].items():
            ok = [r for r in fam["rows"] if r["structure"] == name and r["status"] == "ok"]
            b = f["build"]
            last = ok[-1] if ok else {}
            peak = last.get("peak_rss_growth")
            lines.append(f"{name:12s} {f['max_triangles'] or 0:>10,} "
                         f"{(b['a'] if b else float('nan')):9.2f} {(b['better'] if b else '-'):>8s} "
                         f"{(min(b['residual_power'], b['residual_nlogn']) if b else float('nan')):6.0%} "
                         f"{(f['build_large']['a'] if f.get('build_large') else float('nan')):7.2f} "
                         f"{last.get('bytes_per_triangle', float('nan')):7.1f} "
                         f"{(peak / last['triangles'] if peak else float('nan')):10.1f}  {fam['stopped'].get(name, '')}")
        for set_name in ("camera", "random"):
            lines.append(f"-- {set_name} rays, closest hit: smallest -> largest size, best model (relative residual), "
                         f"power exponent e")
            for name, f in fam["fits"].items():
                ok = [r for r in fam["rows"] if r["structure"] == name and r["status"] == "ok"
                      and set_name in r.get("rays", {})]
                g = f[set_name]
                parts = []
                for th in thr:
                    parts.append(f"ns/ray {th}t {_ends(ok, lambda r: r['rays'][set_name][f'threads_{th}']['ns_per_ray'])}"
                                 f" {_fmt_fit(g[f'ns_threads_{th}'])}")
                parts.append(f"nodes {_ends(ok, lambda r: r['rays'][set_name]['nodes_per_ray'])} {_fmt_fit(g['nodes'])}")
                parts.append(f"tests {_ends(ok, lambda r: r['rays'][set_name]['tests_per_ray'])} {_fmt_fit(g['tests'])}")
                lines.append(f"  {name:12s} " + "; ".join(parts))
    return "\n".join(lines)


def plot_scaling(results, path):
    """Log-log plot of the study: one row per family; build seconds, memory (``nbytes`` solid, peak RSS
    growth dashed), ns per ray on camera and random rays (1 thread solid, the most threads dashed), and
    nodes and tests per ray (camera solid, random dashed), against triangles (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = list(results["families"].items())
    thr = results["config"]["thread_counts"]
    fig, axes = plt.subplots(len(fams), 6, figsize=(26, 4.2 * len(fams)), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for i, (family, fam) in enumerate(fams):
        names = list(fam["fits"])
        for k, name in enumerate(names):
            ok = [r for r in fam["rows"] if r["structure"] == name and r["status"] == "ok"]
            if not ok:
                continue
            n = np.array([r["triangles"] for r in ok], float)
            col = cmap(k % 10)
            ax = axes[i]
            b = fam["fits"][name]["build"]
            ax[0].plot(n, [r["build_seconds"] for r in ok], "o-", color=col,
                       label=f"{name}" + (f" (n^{b['a']:.2f})" if b else ""))
            ax[1].plot(n, [r["nbytes"] for r in ok], "o-", color=col, label=name)
            ax[1].plot(n, [r.get("peak_rss_growth") or np.nan for r in ok], "x--", color=col)
            for j, set_name in enumerate(("camera", "random")):
                for th, style in zip(thr, ("o-", "s--")):
                    ax[2 + j].plot(n, [r["rays"][set_name][f"threads_{th}"]["ns_per_ray"] for r in ok], style,
                                   color=col, label=f"{name}" if th == thr[0] else None)
            for set_name, style in (("camera", "o-"), ("random", "s--")):
                ax[4].plot(n, [r["rays"][set_name]["nodes_per_ray"] for r in ok], style, color=col,
                           label=name if set_name == "camera" else None)
                ax[5].plot(n, [r["rays"][set_name]["tests_per_ray"] for r in ok], style, color=col,
                           label=name if set_name == "camera" else None)
        titles = ("build seconds", "bytes: nbytes (solid), peak RSS growth (dashed)",
                  f"ns/ray camera: {thr[0]} thread solid, {thr[-1]} dashed",
                  f"ns/ray random: {thr[0]} thread solid, {thr[-1]} dashed",
                  "nodes/ray: camera solid, random dashed", "triangle tests/ray: camera solid, random dashed")
        for ax, title in zip(axes[i], titles):
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("triangles")
            ax.set_title(f"{family}: {title}", fontsize=9)
            ax.grid(alpha=0.3, which="both")
        axes[i][0].legend(fontsize=7)
        axes[i][2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_scaling(results, out, plot=True):
    """Write ``OUT/scaling.json`` (and ``OUT/scaling.png``); returns the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "scaling.json"]
    paths[0].write_text(json.dumps(results, indent=1, default=float))
    if plot:
        plot_scaling(results, out / "scaling.png")
        paths.append(out / "scaling.png")
    return paths


# ---------------------------------------------------------------------------------------- command line
def add_scaling_arguments(p):
    """Add the study's own options to ``spacetrees bench`` (it shares ``--structures``, ``--threads``,
    ``--repeats``, ``--camera``, ``--random-rays``, ``--seed``, ``--out``, ``--max-build-seconds``,
    ``--quick``, ``--no-plot`` and ``--no-progress`` with the bench)."""
    p.add_argument("--scaling", action="store_true",
                   help="the scaling study instead: build time, memory and ns per ray against scene size, "
                        "with fitted exponents, for every structure (writes scaling.json, scaling.png)")
    p.add_argument("--sizes", default=None,
                   help="--scaling: comma-separated triangle counts (default 1e3,3e3,...,1e7; --quick up to 1e5, "
                        "builds over 30 s and brute force over 12k triangles skipped)")
    p.add_argument("--families", default=None,
                   help=f"--scaling: scene families among {','.join(FAMILIES)} (default torus)")
    p.add_argument("--max-memory-gb", type=float, default=6.0,
                   help="--scaling: skip a size whose predicted peak memory exceeds this (default 6)")


def scaling_config_from_args(args):
    """The study's configuration from parsed ``spacetrees bench --scaling`` options."""
    quick = bool(getattr(args, "quick", False))
    sizes = [int(float(s)) for s in args.sizes.split(",") if s.strip()] if args.sizes else \
        list(QUICK_SIZES if quick else DEFAULT_SIZES)
    structures = [s.strip() for s in args.structures.split(",") if s.strip()] if args.structures else None
    families = [s.strip() for s in args.families.split(",") if s.strip()] if args.families else ["torus"]
    return make_scaling_config(
        families=families, sizes=sizes, structures=structures, threads=args.threads,
        repeats=args.repeats if args.repeats is not None else 3,
        camera=args.camera or ((128, 128) if quick else (256, 256)),
        random_rays=args.random_rays if args.random_rays is not None else (16384 if quick else 65536),
        seed=args.seed, max_build_seconds=min(args.max_build_seconds, 30.0) if quick else args.max_build_seconds,
        brute_max_work=5e7 if quick else 5e8, max_memory_gb=args.max_memory_gb,
        max_query_seconds=args.max_query_seconds if args.max_query_seconds is not None else 30.0,
        out=args.out, plot=not args.no_plot, progress=not args.no_progress, quick=quick)


def main_from_args(args):
    """Run ``spacetrees bench --scaling`` from its parsed options; returns the exit status."""
    import warnings

    config = scaling_config_from_args(args)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*TBB.*")
        results = run_scaling(config, checkpoint=lambda r: write_scaling(dict(r, partial=True), config["out"], False))
    paths = write_scaling(results, config["out"], config["plot"])
    print(format_scaling(results))
    print("\nwrote " + ", ".join(map(str, paths)))
    return 0


def format_markdown(results):
    """The study as Markdown tables for the README: per family, one row per structure (sizes reached,
    build and memory growth, and per ray set the ns per ray with 1 thread, its best model and exponent,
    and the nodes and tests per ray)."""
    cfg = results["config"]
    lines = []
    for family, fam in results["families"].items():
        lines.append(f"**{family}** ({', '.join(f'{v:,}' for v in fam['sizes'].values())} triangles)")
        lines.append("")
        lines.append("| structure | sizes measured | build n^a (better model, residual): all sizes; from 100k | bytes/triangle "
                     "(nbytes n^a) | peak RSS growth / triangle | camera ns/ray 1 thr / "
                     f"{cfg['thread_counts'][-1]} thr, best model (residual) | camera nodes / tests per ray "
                     "| random ns/ray 1 thr, best model (residual) | random nodes / tests per ray |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for name, f in fam["fits"].items():
            ok = [r for r in fam["rows"] if r["structure"] == name and r["status"] == "ok"]
            if not ok:
                lines.append(f"| `{name}` | none: {fam['stopped'].get(name, '')} |||||||")
                continue
            b, nb = f["build"], f["nbytes"]
            first, last = ok[0], ok[-1]
            def bfit(b):
                return f"n^{b['a']:.2f} ({b['better']}, {min(b['residual_power'], b['residual_nlogn']):.0%})" \
                    if b else "-"
            build = f"{bfit(b)}; from 100k: {bfit(f.get('build_large'))}"
            mem = (f"{first['bytes_per_triangle']:.0f} -> {last['bytes_per_triangle']:.0f}"
                   + (f" (n^{nb['a']:.2f})" if nb else ""))
            peak = last.get("peak_rss_growth")
            peak = f"{peak / last['triangles']:.0f}" if peak else "-"
            cells = []
            for set_name in ("camera", "random"):
                g = f[set_name]
                def ns(th, r=None):
                    return [x["rays"][set_name][f"threads_{th}"]["ns_per_ray"] for x in ok]
                v1 = ns(1)
                fit1 = g["ns_threads_1"]
                txt = f"{v1[0]:,.0f} -> {v1[-1]:,.0f}"
                if set_name == "camera" and cfg["thread_counts"][-1] != 1:
                    vt = ns(cfg["thread_counts"][-1])
                    txt += f" / {vt[0]:,.0f} -> {vt[-1]:,.0f}"
                txt += f", {_fmt_fit(fit1)}" if fit1 else ""
                work = (f"{first['rays'][set_name]['nodes_per_ray']:.1f} -> {last['rays'][set_name]['nodes_per_ray']:.1f}"
                        f" ({_fmt_fit(g['nodes'])}) / {first['rays'][set_name]['tests_per_ray']:.1f} -> "
                        f"{last['rays'][set_name]['tests_per_ray']:.1f} ({_fmt_fit(g['tests'])})")
                cells += [txt, work]
            sizes = f"{first['triangles']:,} - {last['triangles']:,}"
            lines.append(f"| `{name}` | {sizes} | {build} | {mem} | {peak} | " + " | ".join(cells) + " |")
        lines.append("")
        for name, why in fam["stopped"].items():
            lines.append(f"* `{name}`: {why}")
        lines.append("")
    return "\n".join(lines)
